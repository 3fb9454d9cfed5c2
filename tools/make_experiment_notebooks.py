"""Write the experiment notebooks (02-04) from their cell sources; run once, commit the result.

The notebooks stay thin: they import the package, run a shipped scenario (shortened when the
environment variable SLOPEBAL_TEST_MODE=1, as the test suite sets it) and plot the logs.
"""

import hashlib
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent.parent / "notebooks"

PREAMBLE = """import os
import tempfile
from pathlib import Path

from IPython.display import Image, display

from slopebal_drake.experiments import comparison_rows, format_table, run_scenario
from slopebal_drake.scenario import load_scenario

TEST_MODE = os.environ.get("SLOPEBAL_TEST_MODE") == "1"
OUT = Path(tempfile.mkdtemp(prefix="slopebal_nb_"))"""


IMPACT_THRESHOLDS = """## Where the mechanism appears: impact thresholds

At the paper's 1.15 m/s **both** variants fall on the default (series-elastic) robot (the
logic variant's estimate stays within 0.02 deg of flat: it falls because the push is too strong
for the balance control, not because of the estimate). The impact-threshold study
(`slopebal sweep impact_threshold`, bisection on the speed at impact to 0.02 m/s, 6 s runs,
point contact; the bob strikes the torso shell's front face at 0.80 m) measured:

| mode | largest speed survived | smallest speed that falls |
|---|---|---|
| logic (the paper) | 0.703 m/s | 0.721 m/s |
| always_update (the paper's "without logic") | 0.577 m/s | 0.595 m/s |
| none (flat assumption) | 0.703 m/s | 0.721 m/s |
| imu_pi (ref. [8]) | 0.973 m/s | 0.991 m/s |
| cop_integral (refs. [10], [11]) | 0.901 m/s | 0.919 m/s |

So the paper's mechanism (without the logic the robot takes the tilting feet for a slope and
falls; with it, it recovers) shows between 0.595 and 0.703 m/s. `experiment_I_slow` (0.64 m/s,
14.5 deg release) runs it below.

Nor is it a matter of the admittance's sagittal gains: the `impact_gains` study repeats the
bisection for logic and always_update at K_d^y = 400 / 600 N m/rad x B_d^y = 120 / 240
N m s/rad; the logic variant's limit stays within 0.706-0.777 m/s, always_update's within
0.566-0.594 m/s.

On the hydroelastic foot pads (`impact_threshold_hydroelastic`) both limits are lower: logic
survives 0.523 m/s, always_update 0.453 m/s (falls at 0.467), so between them on those pads
the logic variant stands and always_update falls (but for one stuck stand of always_update at
0.52 m/s, on tilted feet, that `impact_scan`'s finer grid found); at 0.49 m/s the logic
variant is back within 1 deg of its initial waist pitch in 2.90 s, within the 3 s the issue
asks.

After the strike the bob hangs against the torso (it touches the standing robot 5 deg from its
vertical) and the compliant robot yields to it: it settles about 0.7 deg behind its initial waist
pitch (`final_waist_pitch_offset_deg`), which is why the recoveries above take 2.5-3 s: the
1 deg band of `recovery_time_s` is centred on the posture before the strike. Centred on where
the robot comes to rest instead (`settling_time_s`, a row of the tables), the sway is over in
about 1 s (0.97 s at 0.64 m/s, against a 2.48 s recovery). Both times are band crossings that
can jump where a swing grazes 1 deg; `sway_iae_deg_s` (the integral of |pitch - settled pitch|
after the strike, also a row) has no band, for comparing runs. With the
bob taken back 0.5 s after the strike (`impact: {catch: true}`; the `impact_threshold_caught`
study) the logic's limit on point contact rises to 0.721 m/s, always_update's to 0.667 m/s,
the pads' limits to 0.538 (logic) and 0.481 m/s (always_update), and every logic recovery
takes less than 3 s (on the pads at 0.51 m/s: 1.24 s, while always_update falls).

What sets the limit is where the robot stands when the bob arrives: the push drives the COM
toward the heel edge, 6 cm behind the ankles, and the largest speed survived is 15-16 s^-1
times the distance from the resting COM to that edge for every mode but always_update
(`python tools/impact_rest_margin.py`). The series-elastic robot rests with its COM 1.3 cm
behind the ankles (its joints deflect under gravity; eq. (13) and the IK take it as
rigid). On the rigid robot variant (`experiment_I_rigid`) the COM rests 0.1 cm behind them, and
the paper's Experiment I is reproduced at the paper's 1.15 m/s on point contact: logic
recovers, always_update falls (thresholds 1.241 and 0.917 m/s, the last rows below; on the
hydroelastic pads both fall at 1.15 m/s).

The springs make the difference: the `impact_springs` study repeats the bisection with the
series-elastic springs' stiffness multiplied (`spring_scale` in a scenario; a what-if, not
COMAN). With every spring 2, 4, 8 and 16x the data sheet's the logic variant survives 0.973,
1.080, 1.152 and 1.188 m/s, always_update 0.775, 0.847, 0.865 and 0.883 m/s; the leg springs
carry it (legs alone 16x: 1.152 m/s, the waist alone 16x: 0.739 m/s; on the hydroelastic pads
every spring 16x gives 1.009 and 0.739 m/s). So the paper's contrast at
the paper's 1.15 m/s needs about 8x the data sheet's 395 N m/rad in the legs on this model; at
16x it holds with margin (a test). The stiffer robot rests closer over its ankles (COM 0.15 cm
behind them at 16x) and the speed survived per cm of heel margin rises from 15.1 to 20.3 s^-1
(rigid: 21). Nor is it where the bob strikes, which the paper does not say (`impact_strike`):
on the shell's front face the logic variant's limit is 0.811, 0.703 and 0.613 m/s at 0.67,
0.80 and 0.90 m (speed x height about 0.55 m^2/s), and from behind both variants stand at
1.15 m/s with their feet flat (limits 2.662 and 2.159 m/s at 0.80 m). Taking the sag out
in the controller instead (`controller.sag_compensation`, a what-if beyond the paper: each
spring's measured deflection, low-passed, taken off its motor's target; `impact_sag`) puts
the resting COM 0.1-1.1 cm behind the ankles and raises the logic's limit to 0.76-0.88 m/s
(the best with a 1 s filter; slower ones have not taken the sag out by the strike) at the same
15 s^-1 per cm: the sag sets where the robot rests, the springs' stiffness the rate,
and only the rate reaches 1.15 m/s (`docs/figures/impact_limit_vs_heel_margin.png`). The
tables are read from the studies' results when they are present
(`results/studies/<study>`, else the copies committed in `docs/studies/`)."""

THRESHOLD_TABLE = """import csv

import slopebal_drake

# The checkout the package runs from (an editable install), wherever the notebook runs.
REPO = Path(slopebal_drake.__file__).resolve().parents[1]
for study in ("impact_threshold", "impact_gains", "impact_threshold_hydroelastic",
              "impact_threshold_caught", "impact_springs", "impact_strike",
              "impact_threshold_settled", "impact_sag"):
    for root in (REPO / "results" / "studies", REPO / "docs" / "studies"):
        table = root / study / "thresholds.csv"
        if table.is_file():
            print(f"{study} ({root.relative_to(REPO)}):")
            for row in csv.DictReader(open(table)):
                label = row["mode"] if study.startswith("impact_threshold") else (
                    f"{row['bisection']} {row['mode']}")
                print(f"  {label:26s} survives {float(row['threshold']):.3f} m/s, "
                      f"falls at {float(row['first_failure']):.3f} m/s ({row['runs']} runs)")
            break
    else:
        print(f"no {study} results found")"""


CONTROLLER = """**The controller these runs use.** The scenario files run eq. (13) (the paper's
stiff-robot formula, `controller.compliant: false`) with `K_d = (225, 400)` N m/rad and
`B_d = (135, 120)` N m s/rad, `[lateral, sagittal]`: not the paper's printed eq. (12) with
`(225, 110)` and `(135, 50)`, whose discrete law is unstable on this robot and in the reduced
model of Fig. 3 (notebook 05, the README's "Stability at the paper's gains"). The tables'
"paper" column holds the paper's numbers, measured on COMAN with its own configuration."""


def notebook(title, intro, name, short_duration, extra_cells):
    cells = [
        new_markdown_cell(f"# {title}\n\n{intro}\n\n{CONTROLLER}\n\n"
                          f"With `SLOPEBAL_TEST_MODE=1` (as the test suite sets it) the run is "
                          f"shortened to {short_duration} s; its numbers are then not the full "
                          "run's."),
        new_code_cell(PREAMBLE),
        new_code_cell(
            f'scenario = load_scenario("{name}")\n'
            f"if TEST_MODE:\n    scenario.duration_s = {short_duration}\n"
            "print(scenario.description, '-', scenario.duration_s, 's')"
        ),
        new_code_cell(
            "metrics = run_scenario(scenario, OUT, progress=not TEST_MODE)\n"
            "print(format_table(comparison_rows(metrics)))"
        ),
    ]
    cells += extra_cells
    for i, cell in enumerate(cells):  # stable ids: regenerating gives the same files
        cell.id = hashlib.sha1(f"{name}/{i}".encode()).hexdigest()[:8]
    nb = new_notebook(cells=cells)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    return nb


def figures(*names):
    return new_code_cell(
        "for name in " + repr(list(names)) + ":\n"
        "    path = OUT / name\n"
        "    if path.exists():\n"
        "        display(Image(filename=str(path)))"
    )


def main():
    nbs = {
        "02_experiment_I_impact.ipynb": notebook(
            "Experiment I: impact on flat ground, with and without the logic",
            "A 5 kg bob on a 0.75 m pendulum, released at 25 deg, strikes the torso at 5 deg "
            "from the vertical (about 1.15 m/s). The same impact is run with the logic-based "
            "estimator and with `always_update` (the paper's \"without logic\"). The paper "
            "reports that without the logic the robot takes the foot tilt for a slope and "
            "falls, while with it the robot recovers (Fig. 7, 8).",
            "experiment_I", 2.5,
            [figures("fig8_impact.png"),
             new_markdown_cell("Per-mode numbers (recovery time, largest estimate error, "
                               "largest foot tilt):"),
             new_code_cell("metrics['variants']"),
             new_markdown_cell(IMPACT_THRESHOLDS),
             new_code_cell(THRESHOLD_TABLE),
             new_code_cell(
                 'low = load_scenario("experiment_I_slow")\n'
                 "if TEST_MODE:  # long enough for always_update's fall (3.4 s after the strike)\n"
                 "    low.duration_s = 5.2\n"
                 'OUT_LOW = OUT / "experiment_I_slow"\n'
                 "metrics_low = run_scenario(low, OUT_LOW, progress=not TEST_MODE)\n"
                 "print(format_table(comparison_rows(metrics_low)))\n"
                 'path = OUT_LOW / "fig8_impact.png"\n'
                 "if path.exists():\n"
                 "    display(Image(filename=str(path)))\n"
                 "metrics_low['variants']"),
             ],
        ),
        "03_experiment_II_slope.ipynb": notebook(
            "Experiment II: a changing slope leaning the robot backward",
            "Board pitch from 0 to -14 deg and back, period 2.8 s (Fig. 9-11). The paper "
            "reports a mean |rate| of the filtered estimate of 9.5 deg/s, x_cop within "
            "(-0.04, 0.11) m and the waist pitch within (-7, 3) deg. This model swings less "
            "than the paper's robot on the same board (the full run: x_cop (-0.024, 0.021) m, "
            "waist pitch (-2.08, 1.01) deg); `docs/studies.md` (`slope_gains`) shows how the "
            "sagittal gains change that.",
            "experiment_II", 5.2,
            [figures("fig10_inclination.png", "fig11_cop_attitude.png")],
        ),
        "04_experiment_III_surfboard.ipynb": notebook(
            "Experiment III: the surfboard, with a bottle on the waist",
            "Pitch (14 deg p-p, 2.8 s) and roll (10 deg p-p, 3.3 s) at once, with a 0.5 kg "
            "bottle standing on a tray on the waist (Fig. 12). The paper gives no amplitudes or "
            "periods for this experiment and no COP or attitude ranges: these are this project's "
            "specification (the README, Experiment III), and the paper's claim is only that "
            "the robot balances, the waist level and the bottle upright. The bottle's largest "
            "tilt is taken after the ramp-in (`bottle_max_tilt_whole_run_deg` has the whole "
            "run's).",
            "experiment_III", 5.2,
            [figures("fig12_surfboard.png", "fig11_cop_attitude.png")],
        ),
    }
    for name, nb in nbs.items():
        nbformat.write(nb, HERE / name)
        print("wrote", HERE / name)


if __name__ == "__main__":
    main()

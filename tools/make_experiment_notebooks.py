"""Write the experiment notebooks (02-04) from their cell sources; run once, commit the result.

The notebooks stay thin: they import the package, run a shipped scenario (shortened when the
environment variable SLOPEBAL_TEST_MODE=1, as the test suite sets it) and plot the logs.
"""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent.parent / "notebooks"

PREAMBLE = """import os
from pathlib import Path
import tempfile

import matplotlib.pyplot as plt
from IPython.display import Image, display

from slopebal_drake import plotting
from slopebal_drake.experiments import comparison_rows, format_table, run_scenario
from slopebal_drake.scenario import load_scenario

TEST_MODE = os.environ.get("SLOPEBAL_TEST_MODE") == "1"
OUT = Path(tempfile.mkdtemp(prefix="slopebal_nb_"))"""


def notebook(title, intro, name, short_duration, extra_cells):
    cells = [
        new_markdown_cell(f"# {title}\n\n{intro}"),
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
             new_code_cell("metrics['variants']")],
        ),
        "03_experiment_II_slope.ipynb": notebook(
            "Experiment II: a changing slope leaning the robot backward",
            "Board pitch from 0 to -14 deg and back, period 2.8 s (Fig. 9-11). The paper "
            "reports a mean |rate| of the filtered estimate of 9.5 deg/s, x_cop within "
            "(-0.04, 0.11) m and the waist pitch within (-7, 3) deg.",
            "experiment_II", 5.2,
            [figures("fig10_inclination.png", "fig11_cop_attitude.png")],
        ),
        "04_experiment_III_surfboard.ipynb": notebook(
            "Experiment III: the surfboard, with a bottle on the waist",
            "Pitch (14 deg p-p, 2.8 s) and roll (10 deg p-p, 3.3 s) at once, with a 0.5 kg "
            "bottle standing on a tray on the waist (Fig. 12).",
            "experiment_III", 5.2,
            [figures("fig12_surfboard.png", "fig11_cop_attitude.png")],
        ),
    }
    for name, nb in nbs.items():
        nbformat.write(nb, HERE / name)
        print("wrote", HERE / name)


if __name__ == "__main__":
    main()

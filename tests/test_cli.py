"""The command line's help: every command answers ``--help`` with its options and exit 0.

(Bad input through the command line is ``tests/test_cli_errors.py``.)
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from slopebal_drake import cli
from slopebal_drake.scenario import builtin_scenarios
from slopebal_drake.sweep import builtin_studies


def _help(argv, capsys) -> str:
    """The text ``slopebal ARGV`` prints, asserting it exits with status 0."""
    try:
        status = cli.main(argv)
    except SystemExit as e:  # argparse's own -h exits
        status = e.code
    out = capsys.readouterr()
    assert status == 0, out.err
    assert out.err == ""
    return out.out


@pytest.mark.parametrize("name", ["reproduce", "margins", "bench", "sweep"])
@pytest.mark.parametrize("flag", ["-h", "--help"])
def test_command_help_lists_its_options(name, flag, capsys):
    text = _help([name, flag], capsys)
    assert text.startswith(f"usage: slopebal {name}")
    assert "--out DIR" in text


def test_run_help_without_a_name_lists_every_runnable_name(capsys):
    text = _help(["run", "--help"], capsys)
    assert text.startswith("usage: slopebal run")
    for name in ["stand", *builtin_scenarios()]:
        assert name in text, name


@pytest.mark.parametrize("argv", [["run", "experiment_I", "--help"],
                                  ["run", "--help", "experiment_I"],
                                  ["run", "experiment_I", "--out", "somewhere", "-h"]])
def test_run_help_with_a_name_lists_that_experiments_options(argv, capsys):
    text = _help(argv, capsys)
    assert text.startswith("usage: slopebal run experiment_I")
    for option in ("--out DIR", "--duration", "--contact", "--html"):
        assert option in text, option


def test_sweep_help_names_every_shipped_study(capsys):
    text = " ".join(_help(["sweep", "--help"], capsys).split())  # argparse wraps lines
    for name in builtin_studies():
        assert name in text, name


USER_BLOCKS = Path(__file__).resolve().parent / "user_blocks.py"


def test_run_with_a_replaced_block_from_a_file_says_so(tmp_path, capsys):
    """``--replace estimator=FILE.py:NAME`` runs the user's block; the table's first row and
    metrics.json name it."""
    block = f"estimator={USER_BLOCKS}:GateOpenEstimator"
    status = cli.main(["run", "experiment_II", "--out", str(tmp_path / "o"), "--duration", "0.3",
                       "--quiet", "--replace", block])
    out = capsys.readouterr().out
    assert status == 0
    assert re.search(r"replaced controller blocks\s+the paper's\s+estimator = GateOpenEstimator",
                     out), out
    data = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert data["replaced_blocks"] == {"estimator": "GateOpenEstimator"}


def test_run_table_puts_the_papers_column_before_this_runs(tmp_path, capsys):
    """The printed table reads like the README's tables: quantity, paper, this run."""
    status = cli.main(["run", "experiment_III", "--out", str(tmp_path / "o"), "--duration", "0.05",
                       "--quiet"])
    lines = capsys.readouterr().out.splitlines()
    assert status == 0
    header = next(line for line in lines if line.startswith("quantity"))
    assert header.split() == ["quantity", "paper", "this", "run"], header
    # The paper's robot did not fall (False), and this 0.05 s run stood: False beside False;
    # its metrics window has not begun, so this run's bottle column is "-" beside the paper's.
    row = {line.split("  ")[0].strip(): line.split() for line in lines[lines.index(header) + 2:]}
    assert row["fell"][1:] == ["False", "False"], row
    assert row["bottle upright"][2:] == ["True", "-"], row


def test_run_with_a_replacement_breaking_the_contract_is_one_line(tmp_path, capsys):
    status = cli.main(["run", "experiment_II", "--out", str(tmp_path / "o"), "--duration", "0.3",
                       "--quiet", "--replace", f"estimator={USER_BLOCKS}:without_gate"])
    captured = capsys.readouterr()
    assert status == cli.EXIT_USAGE
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err
    assert ("argument --replace: replace['estimator']: the system has no output port 'gate'"
            in lines[0])
    assert not (tmp_path / "o").exists()  # refused before a run: no empty folder left


@pytest.mark.parametrize("target, expected", [
    ("pydrake.systems.primitives:Adder", "calling 'Adder' with no arguments failed (TypeError: "),
    ("{tmp}/factory.py:make", "calling 'make' with no arguments failed (RuntimeError: boom)"),
], ids=["needs_arguments", "raises"])
def test_run_with_a_replacement_factory_that_fails_is_one_line(tmp_path, capsys, target,
                                                               expected):
    # The factory is the user's code: whatever it raises when called with no arguments is
    # one line naming the block and the factory, exit 2, no folder left.
    (tmp_path / "factory.py").write_text("def make():\n    raise RuntimeError('boom')\n")
    status = cli.main(["run", "experiment_II", "--out", str(tmp_path / "o"), "--duration", "0.3",
                       "--quiet", "--replace", "estimator=" + target.format(tmp=tmp_path)])
    captured = capsys.readouterr()
    assert status == cli.EXIT_USAGE
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert lines[0].startswith("slopebal: error: argument --replace: replace['estimator']: ")
    assert expected in lines[0]
    assert not (tmp_path / "o").exists()


def test_a_second_run_into_a_folder_removes_the_firsts_outputs_only(tmp_path, capsys):
    # The first run (experiment_I's two modes, with the replay) leaves logs, a replay and
    # Fig. 8; the second (experiment_II, logic, no replay) must not leave them beside its own.
    out = tmp_path / "o"
    assert cli.main(["run", "experiment_I", "--out", str(out), "--duration", "0.05", "--quiet",
                     "--html"]) == 0
    first = {p.name for p in out.iterdir()}
    assert {"logs_always_update.npz", "replay.html", "fig8_impact.png"} <= first, first
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert cli.main(["run", "experiment_II", "--out", str(out), "--duration", "0.05",
                     "--quiet"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("slopebal: warning: removed "), err
    left = {p.name for p in out.iterdir()}
    assert left == {"metrics.json", "logs_logic.npz", "fig10_inclination.png",
                    "fig11_cop_attitude.png", "notes.txt"}, left
    assert json.loads((out / "metrics.json").read_text())["scenario"]["name"] == "experiment_II"


def test_run_with_eq12_at_unstable_gains_warns_in_one_line_per_axis(tmp_path, capsys):
    """experiment_II_paper_gains runs (it exists to show the instability), and stderr says
    beforehand, one line per axis, that its eq. (12) gains are above damping ratio 1/2."""
    status = cli.main(["run", "experiment_II_paper_gains", "--out", str(tmp_path / "o"),
                       "--duration", "0.05", "--quiet"])
    captured = capsys.readouterr()
    assert status == 0 and (tmp_path / "o" / "metrics.json").exists()
    lines = captured.err.splitlines()
    assert len(lines) == 2 and "Traceback" not in captured.err, captured.err
    for line, axis in zip(lines, ("lateral", "sagittal"), strict=True):
        assert line.startswith(f"slopebal: warning: controller.compliant: true (eq. (12)) with "
                               f"{axis} K_d"), line


def test_reproduce_summary_records_its_options_and_the_papers_column_first(tmp_path, capsys):
    # A scaled or hydroelastic summary must say so: it is not the README's default run.
    out = tmp_path / "r"
    assert cli.main(["reproduce", "--out", str(out), "--duration-scale", "0.01", "--contact",
                     "hydroelastic", "--no-html", "--quiet", "--jobs", "2"]) == 0
    md = (out / "summary.md").read_text().splitlines()
    assert md[0] == "`slopebal reproduce`: contact hydroelastic, durations x 0.01", md[0]
    assert "| quantity | paper | this run |" in md
    data = json.loads((out / "summary.json").read_text())
    assert data["options"] == {"contact": "hydroelastic", "duration_scale": 0.01}
    assert list(data["experiments"]) == list(cli.REPRODUCE)
    ran = json.loads((out / "experiment_II" / "metrics.json").read_text())
    assert ran["scenario"]["contact"] == "hydroelastic"
    assert ran["duration_s"] == pytest.approx(0.01 * 15.0)
    # The worker process's run gives the numbers this process gives for the same scenario.
    here = tmp_path / "here"
    assert cli.main(["run", "experiment_II", "--out", str(here), "--duration", "0.15",
                     "--contact", "hydroelastic", "--quiet"]) == 0
    mine = json.loads((here / "metrics.json").read_text())
    for key in ("realtime_factor", "metadata"):
        ran.pop(key), mine.pop(key)
    assert ran == mine


def test_run_table_says_what_its_window_covers_and_which_blocks_held(tmp_path, capsys):
    # A 2.8 s Experiment II has 0.4 s of metrics after the 2.4 s ramp-in, and a NaN on the
    # encoders from 2.6 s makes the blocks hold: both must be in the printed table.
    from slopebal_drake.scenario import SCENARIO_DIR

    text = (SCENARIO_DIR / "experiment_II.yaml").read_text()
    path = tmp_path / "short_faulty.yaml"
    path.write_text(text + "\nfaults: [{signal: q, kind: nan, start_s: 2.6, duration_s: 0.05}]\n")
    assert cli.main(["run", str(path), "--out", str(tmp_path / "o"), "--duration", "2.8",
                     "--quiet"]) == 0
    out = capsys.readouterr().out
    window = next(line for line in out.splitlines() if line.startswith("metrics over"))
    data = json.loads((tmp_path / "o" / "metrics.json").read_text())
    start, end = data["metrics_window_s"]  # the logged samples: the last is within 5 ms of 2.8
    assert start == pytest.approx(2.4) and 2.795 - 1e-9 <= end <= 2.8 + 1e-9
    assert f"2.4-{end:.3f} s ({end - 2.4:.3f} s logged)" in window, window
    faults = next(line for line in out.splitlines() if line.startswith("faults (held ticks)"))
    held = {b: r for b, r in data["faults"].items() if r["ticks"]}
    assert held and all(f"{b} {r['ticks']} ticks" in faults for b, r in held.items()), faults


def test_margins_into_a_used_folder_leaves_no_section_or_figure_of_the_earlier_run(tmp_path,
                                                                                  capsys):
    # margins.json merges the sections one command writes; a reduced-only run must not keep
    # an earlier run's full-robot section, nor its figures, beside its own.
    out = tmp_path / "m"
    out.mkdir()
    (out / "margins.json").write_text(json.dumps({"full": {"sagittal": {"max_abs_eig": 0.5}}}))
    (out / "full_sagittal_bode.png").write_bytes(b"old")
    (out / "notes.txt").write_text("mine")
    assert cli.main(["margins", "--out", str(out), "--skip-full", "--grid", "3"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("slopebal: warning: removed 2 output(s)"), err
    assert set(json.loads((out / "margins.json").read_text())) == {"reduced"}
    left = {p.name for p in out.iterdir()}
    assert "full_sagittal_bode.png" not in left and "notes.txt" in left, left
    assert {"reduced_sagittal_bode.png", "reduced_lateral_map_delay.png"} <= left, left


def test_margins_set_reaches_the_full_robots_setup(tmp_path, monkeypatch, capsys):
    """``margins --set`` sets the full robot's scenario, in order, and nothing else: the
    reduced model (the paper's Fig. 3) is computed as without it.  The computations are
    replaced by recorders here; the linearisation itself is tested in
    tests/test_full_robot_linearization.py."""
    from slopebal_drake.analysis import full_robot, margins

    seen = {}

    def reduced(out, **kw):
        seen["reduced"] = kw
        return {}

    def full(out, **kw):
        seen["full"] = kw["setup"]
        return {}

    monkeypatch.setattr(margins, "run_reduced_margins", reduced)
    monkeypatch.setattr(full_robot, "run_full_margins", full)
    argv = ["margins", "--out", str(tmp_path / "m"), "--grid", "3",
            "--set", "controller.sag_compensation.enabled=1",
            "--set", "controller.sag_compensation.time_constant_s=0.5"]
    assert cli.main(argv) == 0
    assert seen["reduced"] == {"grid": 3}
    assert seen["full"].settings == (("controller.sag_compensation.enabled", 1.0),
                                     ("controller.sag_compensation.time_constant_s", 0.5))
    s = full_robot.analysis_scenario(seen["full"])
    assert s.name == "flat_balance" and s.controller.sag_compensation.enabled
    assert s.controller.sag_compensation.time_constant_s == 0.5


def test_margins_fd_step_reaches_the_setup_and_the_slow_mode_check_is_printed(
        tmp_path, monkeypatch, capsys):
    """``--fd-step`` is the full robot's finite-difference step, and the printout says whether
    the slowest modes agree with the nonlinear map (recorders stand in for the computations)."""
    from slopebal_drake.analysis import full_robot, margins

    seen = {}

    def full(out, **kw):
        seen["setup"] = kw["setup"]
        mode = {"linear_rate_per_s": 0.11, "simulated_rate_per_s": -0.83, "agrees": False}
        return {"closed_loop": {"slow_modes": [mode], "slow_modes_agree": False}}

    monkeypatch.setattr(margins, "run_reduced_margins", lambda out, **kw: {})
    monkeypatch.setattr(full_robot, "run_full_margins", full)
    assert cli.main(["margins", "--out", str(tmp_path / "m"), "--fd-step", "1e-5"]) == 0
    assert seen["setup"].h == 1e-5 and seen["setup"].settings == ()
    out = capsys.readouterr().out
    assert ("the 1 slowest modes' rates [1/s], linear model / nonlinear map: +0.1100 / -0.8300: "
            "they DISAGREE") in out


def test_margins_prints_each_axis_delay_check(tmp_path, monkeypatch, capsys):
    """One line per axis: the rates either side of the first unstable delay and the verdict,
    or, when no added delay destabilises the axis, that there was nothing to check (a
    recorder stands in for the computation)."""
    from slopebal_drake.analysis import full_robot, margins

    case = {"delay_periods": 20, "predicted_rate_1_s": -3.5, "simulated_rate_1_s": None}
    checks = {"lateral": {"cases": [case], "first_unstable_delay_periods": 23,
                          "agrees": False},
              "sagittal": {"cases": [], "first_unstable_delay_periods": None, "agrees": None}}
    monkeypatch.setattr(margins, "run_reduced_margins", lambda out, **kw: {})
    monkeypatch.setattr(full_robot, "run_full_margins", lambda out, **kw: {"delay_check": checks})
    assert cli.main(["margins", "--out", str(tmp_path / "m")]) == 0
    out = capsys.readouterr().out
    assert ("full lateral: first unstable added delay 23 periods; the swing's rate [1/s], "
            "linear model / simulation: 20 periods -3.500 / -: they DISAGREE") in out
    assert ("full sagittal: no added delay up to 200 periods destabilises the loop (nothing "
            "to check by simulation)") in out


def test_a_failed_full_robot_analysis_is_one_line_and_exit_status_1(tmp_path, monkeypatch,
                                                                    capsys):
    """The full robot's analysis refusing (here a recorder raising the neutral-mode error) ends
    ``margins`` with one line naming it, the reduced model's section kept."""
    from slopebal_drake.analysis import full_robot, margins

    def full(out, **kw):
        raise full_robot.NeutralModeError("split_neutral: expected 3 neutral eigenvalues")

    monkeypatch.setattr(margins, "run_reduced_margins", lambda out, **kw: {"sagittal": {}})
    monkeypatch.setattr(full_robot, "run_full_margins", full)
    assert cli.main(["margins", "--out", str(tmp_path / "m")]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert err.startswith("slopebal margins: the full robot's analysis failed: split_neutral")
    assert json.loads((tmp_path / "m" / "margins.json").read_text()) == {
        "reduced": {"sagittal": {}}}


@pytest.mark.parametrize("name", builtin_scenarios())
def test_scenario_prints_yaml_that_loads_back_to_the_same_scenario(name, capsys):
    from slopebal_drake.scenario import load_scenario, scenario_from_yaml_text

    text = _help(["scenario", name], capsys)
    assert text.startswith(f"# Scenario {name!r}")
    assert scenario_from_yaml_text(text) == load_scenario(name)


def test_scenario_file_edited_and_run_is_the_edited_scenario(tmp_path, capsys):
    """The written file is a complete scenario: every field is there (the defaults too), and an
    edit of one of them is what a run of the file gets."""
    from slopebal_drake.scenario import load_scenario

    path = tmp_path / "mine.yaml"
    assert _help(["scenario", "experiment_II", "--out", str(path)], capsys) == f"wrote {path}\n"
    text = path.read_text()
    for field in ("time_step_s:", "filter_cutoff_hz:", "cop_region:", "latency_s:", "ramp_in_s:"):
        assert field in text, field  # defaults, not in experiment_II.yaml, are written out
    assert "filter_cutoff_hz:" not in Path(cli.__file__).with_name("scenarios").joinpath(
        "experiment_II.yaml").read_text()
    path.write_text(text.replace("filter_cutoff_hz: 8.0", "filter_cutoff_hz: 5.0"))
    edited, shipped = load_scenario(path), load_scenario("experiment_II")
    assert edited.controller.filter_cutoff_hz == 5.0
    shipped.controller.filter_cutoff_hz = 5.0
    assert edited == shipped


def test_run_set_changes_scenario_fields_in_order_before_duration(tmp_path, capsys):
    """--set PATH=VALUE (repeatable) edits the scenario as a study's ``set:`` would: a nested
    field, a list entry, a derived parameter (applied last: the speed is for the pendulum's
    final length, though the length comes after it); --duration still has the last word."""
    out = tmp_path / "o"
    assert cli.main(["run", "experiment_I", "--out", str(out), "--duration", "0.05", "--quiet",
                     "--set", "board.friction=0.4", "--set", "controller.K_d[1]=300",
                     "--set", "controller.K_d[1]=350", "--set", "impact_speed_m_s=0.64",
                     "--set", "impact.length_m=0.9",
                     "--set", "duration_s=9", "--set", "bottle.enabled=true"]) == 0
    ran = json.loads((out / "metrics.json").read_text())["scenario"]
    assert ran["board"]["friction"] == 0.4
    assert ran["controller"]["K_d"] == [225.0, 350.0]  # the later --set wins
    assert ran["duration_s"] == 0.05  # --duration after the --set's
    assert ran["bottle"]["enabled"] is True
    im = ran["impact"]  # the release angle that gives 0.64 m/s at the strike (energy)
    assert im["length_m"] == 0.9
    v = math.sqrt(2 * 9.81 * im["length_m"] * (math.cos(math.radians(im["impact_angle_deg"]))
                                              - math.cos(math.radians(im["release_angle_deg"]))))
    assert v == pytest.approx(0.64, rel=1e-9)
    assert "sole-board friction" in capsys.readouterr().out

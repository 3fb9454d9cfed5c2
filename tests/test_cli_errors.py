"""Bad input through the command line (issue 8): one line on stderr naming the field and the
allowed range, exit status 2, no traceback, nothing simulated.

Scenario files with typos, wrong types, missing files, non-finite numbers, non-positive gains,
periods and masses, ``K_d >= K_s``, a cutoff at or above Nyquist, a COP region outside the
support polygon, a board amplitude beyond the joints' range, ``duration <= 0``, bad faults; and
the CLI's own arguments: unknown experiment names, unwritable output folders, bad options.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from slopebal_drake import cli

# (id, YAML text, substrings the one-line message must contain)
BAD_SCENARIOS = [
    ("unknown_key", "foo: 1\n", ["unknown field foo", "allowed fields"]),
    ("unknown_nested_key", "controller: {Kd: [225, 400]}\n", ["controller.Kd"]),
    ("wrong_type_number", "duration_s: ten\n", ["duration_s", "number"]),
    ("exponent_without_point", "controller: {period_s: 1e-3}\n",
     ["controller.period_s must be a number (got '1e-3'; YAML reads 1e-3 as text: write "
      "1.0e-3)"]),
    ("wrong_type_list", "controller: {K_d: 5}\n", ["controller.K_d", "list"]),
    ("wrong_type_bool", "impact: {enabled: 3}\n", ["impact.enabled", "true or false"]),
    ("nan_duration", "duration_s: .nan\n", ["duration_s", "finite"]),
    ("inf_damping", "controller: {B_d: [135, .inf]}\n", ["controller.B_d[1]", "finite"]),
    ("zero_stiffness", "controller: {K_d: [0, 400]}\n", ["controller.K_d[0]", "> 0"]),
    ("negative_damping", "controller: {B_d: [-1, 120]}\n", ["controller.B_d[0]", "> 0"]),
    ("zero_period", "controller: {period_s: 0}\n", ["controller.period_s", "> 0"]),
    ("zero_time_step", "time_step_s: 0\n", ["time_step_s", "> 0"]),
    ("zero_impact_mass", "impact: {mass_kg: 0}\n", ["impact.mass_kg", "> 0"]),
    ("zero_catch_delay", "impact: {catch: true, catch_delay_s: 0}\n",
     ["impact.catch_delay_s", "> 0"]),
    ("negative_bottle_mass", "bottle: {mass_kg: -0.5}\n", ["bottle.mass_kg", "> 0"]),
    ("Kd_ge_Ks_given", "controller: {K_s: [300, 300], K_d: [300, 200]}\n",
     ["controller.K_d[0]", "< controller.K_s[0] = 300"]),
    ("Kd_ge_Ks_identified", "controller: {K_d: [225, 700]}\n",
     ["controller.K_d[1]", "< 668.3", "identified K_s"]),
    ("cutoff_at_nyquist", "controller: {filter_cutoff_hz: 500}\n",
     ["controller.filter_cutoff_hz", "(0, 500) Hz", "Nyquist"]),
    ("cutoff_above_nyquist", "controller: {period_s: 0.004, filter_cutoff_hz: 200}\n",
     ["controller.filter_cutoff_hz", "(0, 125) Hz"]),
    ("cop_region_outside_polygon", "controller: {cop_region: [-0.07, 0.10, -0.09, 0.09]}\n",
     ["controller.cop_region", "-0.06 < x- < x+ < 0.13", "support polygon"]),
    ("cop_region_inverted", "controller: {cop_region: [0.05, 0.0, -0.09, 0.09]}\n",
     ["controller.cop_region"]),
    ("board_amplitude_beyond_range", "board: {pitch: {sinusoids: [{amplitude_deg: 31}]}}\n",
     ["board.pitch", "[-30, 30] deg"]),
    ("board_ramp_beyond_range", "board: {roll: {ramp_to_deg: -35}}\n",
     ["board.roll", "[-30, 30] deg"]),
    ("ik_tolerance_too_loose", "controller: {ik_newton_tol: 0.01}\n",
     ["controller.ik_newton_tol", "[1e-12, 0.0001]"]),
    ("duration_zero", "duration_s: 0\n", ["duration_s", "> 0"]),
    ("duration_negative", "duration_s: -2\n", ["duration_s", "> 0"]),
    ("negative_seed", "seed: -1\n", ["seed", ">= 0"]),
    ("unknown_variant", "robot_variant: soft\n", ["robot_variant", "series_elastic, rigid"]),
    ("unknown_estimator_mode", "controller: {estimator_mode: magic}\n",
     ["controller.estimator_mode", "logic, always_update, none"]),
    ("not_a_mapping", "- 1\n- 2\n", ["YAML mapping"]),
    ("invalid_yaml", "controller: {K_d: [1, 2}\n", ["not valid YAML"]),
    ("duplicate_field", "duration_s: 1\nduration_s: 2\n", ["duration_s is given twice"]),
    ("fault_unknown_signal", "faults: [{signal: foot, kind: nan}]\n",
     ["faults[0].signal", "wrench_left, wrench_right, imu_orientation, q"]),
    ("fault_after_the_end", "duration_s: 2\nfaults: [{start_s: 3}]\n",
     ["faults[0].start_s", "[0, duration_s = 2)"]),
    ("fault_component_out_of_range", "faults: [{signal: imu_orientation, components: [4]}]\n",
     ["faults[0].components[0]", "[0, 3]"]),
    ("fault_zero_duration", "faults: [{duration_s: 0}]\n", ["faults[0].duration_s", "> 0"]),
    ("compare_mode_twice", "compare_estimator_modes: [logic, logic]\n",
     ["compare_estimator_modes[1]", "listed twice", "once"]),
]


@pytest.fixture(autouse=True)
def nothing_runs(monkeypatch):
    """A case that slipped through validation must fail the test, not start a simulation."""
    from slopebal_drake import experiments, stand

    def refuse(*args, **kwargs):
        raise AssertionError("a bad input reached the simulation")

    monkeypatch.setattr(experiments, "run_scenario", refuse)
    monkeypatch.setattr(stand, "run_stand", refuse)


def _usage_error(argv, capsys) -> str:
    status = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    assert status == cli.EXIT_USAGE, (status, captured.err)
    assert "Traceback" not in captured.err + captured.out
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("slopebal: error: ")
    return lines[0]


@pytest.mark.parametrize("text, expected", [c[1:] for c in BAD_SCENARIOS],
                         ids=[c[0] for c in BAD_SCENARIOS])
def test_bad_scenario_file(tmp_path, capsys, text, expected):
    path = tmp_path / "mine.yaml"
    path.write_text(text)
    line = _usage_error(["run", path, "--out", tmp_path / "out"], capsys)
    assert "mine.yaml" in line
    for part in expected:
        assert part in line, (part, line)
    assert not (tmp_path / "out").exists()


def test_impact_off_the_torso_shell_is_one_line(tmp_path, capsys):
    """A strike height inside the scenario's range but off the torso shell's face is found when
    the diagram is built; it is still a one-line usage error naming the field."""
    path = tmp_path / "high.yaml"
    path.write_text("impact: {enabled: true, target_height_m: 0.94}\nduration_s: 1.5\n")
    line = _usage_error(["run", path, "--out", tmp_path / "out", "--quiet"], capsys)
    assert "impact.target_height_m = 0.94 m is off the torso shell's front face" in line
    assert not (tmp_path / "out").exists()  # refused before a run: no empty folder left


def test_a_refused_run_keeps_an_existing_output_folder(tmp_path, capsys):
    """The empty folder a refused run created is removed, but a folder the user made is not."""
    path = tmp_path / "high.yaml"
    path.write_text("impact: {enabled: true, target_height_m: 0.94}\nduration_s: 1.5\n")
    (tmp_path / "mine").mkdir()
    _usage_error(["run", path, "--out", tmp_path / "mine", "--quiet"], capsys)
    assert (tmp_path / "mine").is_dir()


def test_scenario_file_that_is_not_text(tmp_path, capsys):
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"\xff\xfe\x00\x01")
    assert "not UTF-8" in _usage_error(["run", path, "--out", tmp_path / "o"], capsys)


def _a_file(tmp_path):
    path = tmp_path / "a_file"
    path.write_text("")
    return path


def _flat(*extra):
    """The argv of a flat_balance run into ``d / "o"`` with ``extra`` arguments."""
    return lambda d: ["run", "flat_balance", "--out", d / "o", *extra]


BAD_ARGUMENTS = [
    ("unknown_experiment", lambda d: ["run", "experiment_IV", "--out", d / "o"],
     ["unknown experiment 'experiment_IV'", "experiment_II"]),
    ("missing_file", lambda d: ["run", d / "nope.yaml", "--out", d / "o"],
     ["scenario file not found", "nope.yaml"]),
    ("folder_named_yaml", lambda d: ["run", d, "--out", d / "o"], ["unknown experiment"]),
    ("out_is_a_file", lambda d: ["run", "flat_balance", "--out", _a_file(d)],
     ["argument --out", "not a directory"]),
    ("out_cannot_be_created", lambda d: ["run", "flat_balance", "--out", _a_file(d) / "sub"],
     ["argument --out", "cannot write"]),
    ("reproduce_out_cannot_be_created",
     lambda d: ["reproduce", "--out", _a_file(d) / "sub"], ["argument --out", "cannot write"]),
    ("missing_out", lambda d: ["run", "flat_balance"], ["--out"]),
    ("scenario_unknown", lambda d: ["scenario", "experiment_IV"],
     ["argument NAME_OR_YAML", "unknown scenario 'experiment_IV'", "experiment_II"]),
    ("scenario_missing_file", lambda d: ["scenario", d / "nope.yaml"],
     ["argument NAME_OR_YAML", "scenario file not found"]),
    ("scenario_out_cannot_be_written",
     lambda d: ["scenario", "flat_balance", "--out", _a_file(d) / "sub.yaml"],
     ["argument --out", "cannot write"]),
    ("set_without_value", _flat("--set", "board.friction"),
     ["argument --set", "expected PATH=VALUE, got 'board.friction'"]),
    ("set_unknown_field", _flat("--set", "board.grip=1"),
     ["argument --set", "unknown field 'grip' of BoardScenario", "friction"]),
    ("set_out_of_range", _flat("--set", "board.friction=2"),
     ["board.friction must be in (0, 1.5] (got 2.0)"]),
    ("set_nan_for_an_integer", _flat("--set", "seed=nan"),
     ["argument --set", "setting 'seed': must be a finite number (got nan)"]),
    ("set_text_for_a_number", _flat("--set", "board.friction=slippery"),
     ["argument --set", "board.friction", "got the string 'slippery'"]),
    ("set_mode_of_a_comparison",
     lambda d: ["run", "experiment_I", "--out", d / "o", "--set", "controller.estimator_mode=none"],
     ["argument --set", "compare_estimator_modes (logic, always_update)", "ignore it"]),
    ("set_impact_speed_without_a_pendulum", _flat("--set", "impact_speed_m_s=0.5"),
     ["argument --set", "'impact_speed_m_s'", "no impact (impact.enabled is false)"]),
    ("replace_without_module", _flat("--replace", "estimator=Feet"),
     ["argument --replace", "expected BLOCK=MODULE:NAME"]),
    ("replace_unknown_block", _flat("--replace", "planner=math:sqrt"),
     ["argument --replace", "'planner' is not a replaceable controller block", "estimator"]),
    ("replace_missing_file", lambda d: ["run", "flat_balance", "--out", d / "o", "--replace",
                                        f"estimator={d / 'nope.py'}:Feet"],
     ["argument --replace", "cannot import", "nope.py"]),
    ("replace_missing_name", _flat("--replace", "estimator=math:NoSuchEstimator"),
     ["argument --replace", "'math' has no callable 'NoSuchEstimator'"]),
    ("out_empty", lambda d: ["run", "flat_balance", "--out", ""],
     ["argument --out", "expected a folder path, got ''"]),
    ("sweep_out_empty", lambda d: ["sweep", "envelope_ci", "--out", ""],
     ["argument --out", "expected a folder path"]),
    ("duration_zero", lambda d: ["run", "flat_balance", "--out", d / "o", "--duration", "0"],
     ["argument --duration", "positive"]),
    ("duration_negative",
     lambda d: ["run", "flat_balance", "--out", d / "o", "--duration", "-1"],
     ["argument --duration"]),
    ("duration_nan", lambda d: ["run", "flat_balance", "--out", d / "o", "--duration", "nan"],
     ["argument --duration", "positive"]),
    ("duration_text", lambda d: ["run", "flat_balance", "--out", d / "o", "--duration", "x"],
     ["argument --duration", "number"]),
    ("stand_duration_zero", lambda d: ["run", "stand", "--out", d / "o", "--duration", "0"],
     ["argument --duration"]),
    ("unknown_contact", lambda d: ["run", "flat_balance", "--out", d / "o", "--contact", "mesh"],
     ["argument --contact", "point", "hydroelastic"]),
    ("unknown_option", lambda d: ["run", "flat_balance", "--out", d / "o", "--bogus"],
     ["--bogus"]),
    ("no_command", lambda d: [], ["COMMAND"]),
    ("run_without_name", lambda d: ["run", "--out", d / "o"], ["NAME_OR_YAML"]),
    ("unknown_command", lambda d: ["fly"], ["fly"]),
    ("reproduce_scale_zero",
     lambda d: ["reproduce", "--out", d / "o", "--duration-scale", "0"],
     ["argument --duration-scale"]),
    ("margins_grid_too_small", lambda d: ["margins", "--out", d / "o", "--grid", "1"],
     ["argument --grid", "[3, 401]"]),
    ("margins_grid_not_an_integer", lambda d: ["margins", "--out", d / "o", "--grid", "3.5"],
     ["argument --grid", "expected an integer in [3, 401], got '3.5'"]),
    ("margins_set_unknown_field",
     lambda d: ["margins", "--out", d / "o", "--set", "controller.grip=1"],
     ["argument --set", "unknown field 'grip' of ControllerScenario"]),
    ("margins_set_out_of_range",
     lambda d: ["margins", "--out", d / "o", "--set", "controller.sag_compensation.gain=2",
                "--set", "controller.sag_compensation.enabled=1"],
     ["argument --set", "controller.sag_compensation.gain must be in [0, 1] (got 2.0)"]),
    ("margins_set_of_a_disabled_option",
     lambda d: ["margins", "--out", d / "o", "--set",
                "controller.sag_compensation.time_constant_s=0.5"],
     ["argument --set", "controller.sag_compensation.enabled is false"]),
    ("margins_set_with_skip_full",
     lambda d: ["margins", "--out", d / "o", "--skip-full", "--set", "controller.K_d[1]=300"],
     ["argument --set", "--skip-full skips"]),
    ("margins_fd_step_too_small", lambda d: ["margins", "--out", d / "o", "--fd-step", "1e-7"],
     ["argument --fd-step", "must be in [1e-06, 1e-05] (got 1e-7)"]),
    ("margins_fd_step_text", lambda d: ["margins", "--out", d / "o", "--fd-step", "small"],
     ["argument --fd-step", "expected a number in [1e-06, 1e-05], got 'small'"]),
    ("margins_fd_step_with_skip_full",
     lambda d: ["margins", "--out", d / "o", "--skip-full", "--fd-step", "1e-5"],
     ["argument --fd-step", "--skip-full skips"]),
    ("bench_repeats_not_an_integer", lambda d: ["bench", "--out", d / "o", "--repeats", "x"],
     ["argument --repeats", "expected an integer >= 1, got 'x'"]),
    ("override_moves_fault_past_the_end", lambda d: ["run", _fault_file(d), "--out", d / "o",
                                                     "--duration", "0.1"],
     ["faults[0].start_s", "[0, duration_s = 0.1)"]),
]


@pytest.mark.parametrize("argv", [
    ["margins", "--grid", "1"],
    ["margins", "--grid", "402"],
    ["bench", "--repeats", "0"],
], ids=["margins_grid_1", "margins_grid_402", "bench_repeats_0"])
def test_an_out_of_range_option_creates_no_output_folder(tmp_path, capsys, argv):
    line = _usage_error([*argv, "--out", tmp_path / "o"], capsys)
    assert f"argument {argv[1]}: must be " in line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("address", ["not an address", "tcp://127.0.0.1:1"],
                         ids=["malformed", "nothing_listening"])
def test_sweep_scheduler_that_cannot_be_reached_is_one_line(tmp_path, capsys, monkeypatch,
                                                            address):
    monkeypatch.setattr("slopebal_drake.sweep.SCHEDULER_CONNECT_TIMEOUT_S", 1.0)
    line = _usage_error(["sweep", "impact_threshold_ci", "--out", tmp_path / "o", "--quiet",
                         "--scheduler", address], capsys)
    assert f"argument --scheduler: cannot connect to the Dask scheduler at {address!r}" in line
    assert not (tmp_path / "o").exists()  # nothing written: no study.json, no runs/


def test_sweep_unreachable_scheduler_leaves_the_users_folder_as_it_was(tmp_path, capsys,
                                                                       monkeypatch):
    monkeypatch.setattr("slopebal_drake.sweep.SCHEDULER_CONNECT_TIMEOUT_S", 1.0)
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    _usage_error(["sweep", "impact_threshold_ci", "--out", out, "--quiet",
                  "--scheduler", "tcp://127.0.0.1:1"], capsys)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_sweep_dask_client_that_fails_to_start_is_one_line(tmp_path, capsys, monkeypatch):
    # distributed's Client raised a bare AssertionError (its IO loop thread not up within
    # 10 s) once in a full test run on a loaded machine: still no scheduler, still one line.
    import distributed

    def fail_to_start(*args, **kwargs):
        raise AssertionError

    monkeypatch.setattr(distributed, "Client", fail_to_start)
    line = _usage_error(["sweep", "impact_threshold_ci", "--out", tmp_path / "o", "--quiet",
                         "--scheduler", "tcp://127.0.0.1:1"], capsys)
    assert line.endswith("cannot connect to the Dask scheduler at 'tcp://127.0.0.1:1' "
                         "(AssertionError)"), line
    assert not (tmp_path / "o").exists()


def _fault_file(tmp_path):
    path = tmp_path / "fault.yaml"
    path.write_text("duration_s: 1.0\nfaults: [{signal: q, kind: nan, start_s: 0.5}]\n")
    return path


@pytest.mark.parametrize("make_argv, expected", [c[1:] for c in BAD_ARGUMENTS],
                         ids=[c[0] for c in BAD_ARGUMENTS])
def test_bad_argument(tmp_path, capsys, make_argv, expected):
    line = _usage_error(make_argv(tmp_path), capsys)
    for part in expected:
        assert part in line, (part, line)


def test_at_least_25_bad_input_cases():
    assert len(BAD_SCENARIOS) + 1 + len(BAD_ARGUMENTS) >= 25


@pytest.mark.parametrize("argv", [
    ["run", "experiment_IV", "--out", "{tmp}/o"],
    ["run", "{tmp}/bad.yaml", "--out", "{tmp}/o"],
], ids=["unknown_experiment", "bad_file"])
def test_the_real_process_prints_one_line_and_exits_2(tmp_path, argv):
    (tmp_path / "bad.yaml").write_text("controller: {filter_cutoff_hz: 800}\n")
    argv = [a.format(tmp=tmp_path) for a in argv]
    proc = subprocess.run([sys.executable, "-m", "slopebal_drake.cli", *argv],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == "" and "Traceback" not in proc.stderr
    assert len(proc.stderr.splitlines()) == 1 and proc.stderr.startswith("slopebal: error:")


def test_the_bench_script_names_itself_in_its_usage_and_errors(capsys):
    # benchmarks/run_bench.py runs `slopebal bench` alone: its help and its one-line errors
    # name the script the user typed, not `slopebal bench`.
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "run_bench.py"
    proc = subprocess.run([sys.executable, str(script), "--seconds", "-1", "--out", "unused"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.splitlines() == [
        "python benchmarks/run_bench.py: error: argument --seconds: expected a finite "
        "positive number, got '-1'"]
    with pytest.raises(SystemExit):
        cli.main(["--help"], command="bench", prog="python benchmarks/run_bench.py")
    assert capsys.readouterr().out.startswith("usage: python benchmarks/run_bench.py [-h] --out")


def test_ctrl_c_is_one_line_exit_130_and_leaves_no_empty_folder(tmp_path, capsys, monkeypatch):
    from slopebal_drake import experiments

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(experiments, "run_scenario", interrupted)
    status = cli.main(["run", "flat_balance", "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err
    assert status == cli.EXIT_INTERRUPTED == 130
    assert "Traceback" not in err and err.strip() == "slopebal: interrupted"
    assert not (tmp_path / "o").exists()


def test_sweep_into_a_folder_with_runs_of_other_code_is_one_line(tmp_path, capsys):
    # A run file as an older version of the package wrote it (no code fingerprint): resuming
    # would table it beside this code's runs, so the CLI refuses before running anything.
    out = tmp_path / "o"
    (out / "runs").mkdir(parents=True)
    old = out / "runs" / "old.json"
    old.write_text('{"run_id": "old", "study": "impact_threshold_ci", "status": "ok"}')
    line = _usage_error(["sweep", "impact_threshold_ci", "--out", out, "--quiet"], capsys)
    assert "argument --out:" in line and "1 run(s) of study 'impact_threshold_ci'" in line
    assert "--rerun-stale" in line
    assert sorted(p.name for p in out.rglob("*")) == ["old.json", "runs"]


def test_the_fd_step_range_is_the_analysis_range(tmp_path, capsys):
    """--fd-step's bounds (written out in cli.py, which does not import drake for --help) are
    the analysis' MIN_FD_STEP and MAX_FD_STEP: both ends are accepted, just past them refused."""
    from slopebal_drake.analysis.full_robot import MAX_FD_STEP, MIN_FD_STEP

    parser = cli.build_parser()
    for h in (MIN_FD_STEP, MAX_FD_STEP):
        args = parser.parse_args(["margins", "--out", str(tmp_path / "o"), "--fd-step", repr(h)])
        assert args.fd_step == h
    for h in (MIN_FD_STEP * 0.99, MAX_FD_STEP * 1.01):
        assert cli.main(["margins", "--out", str(tmp_path / "o"), "--fd-step", repr(h)]) == 2
        assert "argument --fd-step: must be in" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()

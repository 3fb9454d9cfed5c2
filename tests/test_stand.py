"""The standing demo's outputs and the slopebal command line."""

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from slopebal_drake import cli
from slopebal_drake.robot.board import BoardProfile
from slopebal_drake.sensors import SUMMARY_FIELDS, SUMMARY_INDEX
from slopebal_drake.stand import StandConfig, compute_metrics, simulate_stand

METRIC_KEYS = {
    "fell",
    "pelvis_height_drift_m",
    "max_foot_slip_m",
    "ft_weight_error_rel",
    "realtime_factor",
}


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("stand")
    status = cli.main(["run", "stand", "--out", str(out), "--duration", "0.5"])
    return status, out


def test_cli_stand_writes_metrics_and_plot(cli_run):
    status, out = cli_run
    assert status == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert METRIC_KEYS <= set(metrics)
    assert metrics["fell"] is False
    assert metrics["simulated_time_s"] == pytest.approx(0.5)
    assert metrics["realtime_factor"] == pytest.approx(  # its definition; speed is for bench
        metrics["simulated_time_s"] / metrics["wall_time_s"], rel=1e-12)
    png = (out / "stand.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def _synthetic(n=101, drop=0.0, tilt=0.0):
    t = np.linspace(0.0, 1.0, n)
    summary = np.zeros((len(SUMMARY_FIELDS), n))
    summary[SUMMARY_INDEX["pelvis_z"]] = 0.5 - drop * t
    summary[SUMMARY_INDEX["pelvis_tilt"]] = tilt * t
    wl = np.zeros((6, n))
    wr = np.zeros((6, n))
    wl[5] = wr[5] = 150.0
    return t, summary, wl, wr


@pytest.mark.parametrize(
    ("drop", "tilt", "fell"),
    [
        (0.0, 0.0, False),
        (0.09, 0.0, False),
        (0.11, 0.0, True),
        (0.0, math.radians(29), False),
        (0.0, math.radians(31), True),
    ],
)
def test_fell_is_judged_from_pelvis_height_and_tilt(drop, tilt, fell):
    t, summary, wl, wr = _synthetic(drop=drop, tilt=tilt)
    m = compute_metrics(t, summary, wl, wr, weight=300.0, sim_time=1.0, wall_time=0.5)
    assert m["fell"] is fell
    assert m["pelvis_height_drift_m"] == pytest.approx(drop)
    assert m["ft_weight_error_rel"] == pytest.approx(0.0)
    assert m["realtime_factor"] == pytest.approx(2.0)


def test_robot_on_a_steep_board_without_compensation_falls():
    """A real fall: the board ramps to -30 deg pitch (toes up) under the rigid robot."""
    config = StandConfig(
        duration=2.5,
        variant="rigid",
        board_profile=BoardProfile.ramp("pitch", math.radians(-30.0), math.radians(40.0), 0.3),
    )
    result = simulate_stand(config)
    assert result.metrics["fell"] is True


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["run", "stand", "--out", "X", "--duration", "-1"], "--duration"),
        (["run", "stand", "--out", "X", "--duration", "abc"], "--duration"),
        (["run", "stand", "--out", "X", "--contact", "soft"], "--contact"),
        (["run", "stand"], "--out"),
        (["run", "walk", "--out", "X"], "NAME"),
        (["fly"], "COMMAND"),
    ],
)
def test_cli_bad_argument_one_line_exit_2(argv, names, capsys, tmp_path):
    argv = [str(tmp_path / a) if a == "X" else a for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert names in err and "Traceback" not in err


def test_cli_out_must_not_be_a_file(tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("x")
    assert cli.main(["run", "stand", "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err


def test_console_script_reports_bad_argument_without_traceback(tmp_path):
    exe = shutil.which("slopebal", path=str(Path(sys.executable).parent))
    cmd = [exe] if exe else [sys.executable, "-m", "slopebal_drake.cli"]
    proc = subprocess.run(
        [*cmd, "run", "stand", "--out", str(tmp_path), "--duration", "0"],
        capture_output=True,
        text=True,
        env={**os.environ, "MPLBACKEND": "Agg"},
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "--duration" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_cli_registries_are_extensible():
    assert "stand" in cli.EXPERIMENTS and "run" in cli.COMMANDS
    cli.register_experiment(
        cli.Experiment("noop", "does nothing", lambda p: None, lambda args: {"ok": True})
    )
    try:
        assert cli.main(["run", "noop", "--out", "/tmp"]) == 0
    finally:
        del cli.EXPERIMENTS["noop"]

"""The command line's help: every command answers ``--help`` with its options and exit 0.

(Bad input through the command line is ``tests/test_cli_errors.py``.)
"""

from __future__ import annotations

import json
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

"""Rebuild a committed study's ``thresholds.csv`` and ``.png`` from ``runs.csv`` and ``study.json``.

The committed study folders in ``docs/studies/`` keep the runs' table, not the per-run result
files, so when :func:`slopebal_drake.sweep.bisection_summary` learns a new column the table can
be replayed from the recorded runs instead of re-running the study (no simulation), and the bar
plot redrawn with it.  The thresholds themselves must come out unchanged; the script stops,
writing nothing, if one does.

    python tools/rebuild_thresholds.py docs/studies/impact_threshold [more study folders]
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from slopebal_drake import sweep


def _value(text: str):
    if text == "":
        return None
    try:
        return float(text)
    except ValueError:
        return text


def rebuild(folder: Path) -> list[Path]:
    spec = sweep.study_from_yaml_text(json.dumps(json.loads((folder / "study.json").read_text())))
    with open(folder / "runs.csv", newline="") as f:
        rows = [{k: _value(v) for k, v in r.items()} for r in csv.DictReader(f)]
    table = sweep.bisection_summary(spec, rows)
    with open(folder / "thresholds.csv", newline="") as f:
        old = {(r["bisection"], r["mode"]): r for r in csv.DictReader(f)}
    for e in table:
        before = old[(e["bisection"], e["mode"])]
        if _value(before["threshold"]) != e["threshold"] or int(before["runs"]) != e["runs"]:
            raise SystemExit(f"{folder}: {e['bisection']} / {e['mode']}: the replayed threshold "
                             f"{e['threshold']} ({e['runs']} runs) differs from the committed "
                             f"{before['threshold']} ({before['runs']} runs)")
    return sweep.write_thresholds(spec, table, folder)  # thresholds.csv and .png


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    for folder in parser.parse_args(argv).folders:
        for path in rebuild(folder):
            print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())

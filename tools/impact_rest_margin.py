"""Why the impact thresholds differ: each mode's resting COM against the heel edge.

``python tools/impact_rest_margin.py [THRESHOLDS_CSV]`` simulates Experiment I's scenario up to
just before the strike for every estimator mode of the impact-threshold study, takes the mean
COM position along B's x axis over the last 0.2 s (ground truth: an evaluation, never a
controller input), and prints it beside the mode's threshold from the study's ``thresholds.csv``
(default: the copy committed in ``docs/studies/impact_threshold``), simulating the study's base
scenario with the study's settings (``base`` and ``set`` in the ``study.json`` beside the CSV,
e.g. ``experiment_I`` with ``contact: hydroelastic`` for
``docs/studies/impact_threshold_hydroelastic``; ``experiment_I`` without one), each row with its
bisection's own ``base`` and ``set`` on top (e.g. the spring scales of
``docs/studies/impact_springs``).  A backward push (the bob strikes the front of the torso)
has ``FOOT_HEEL + x_com`` to go before the COM is over the heel edge, a forward one (the back
of the torso, ``impact.direction: back``, as in ``docs/studies/impact_strike``)
``FOOT_TOE - x_com`` to the toe edge; ``threshold / margin`` compares the modes on that footing.
"""

import csv
import json
import sys
from pathlib import Path

from slopebal_drake.diagram import build_diagram
from slopebal_drake.experiments import impact_time
from slopebal_drake.robot.model import FOOT_HEEL, FOOT_TOE
from slopebal_drake.run import simulate
from slopebal_drake.scenario import load_scenario
from slopebal_drake.sweep import set_scenario_value

DEFAULT_CSV = Path(__file__).resolve().parents[1] / "docs/studies/impact_threshold/thresholds.csv"


def main(path: str | Path = DEFAULT_CSV) -> int:
    rows = list(csv.DictReader(open(path)))
    spec_path = Path(path).with_name("study.json")
    spec = json.loads(spec_path.read_text()) if spec_path.is_file() else {}
    base, settings = spec.get("base", "experiment_I"), spec.get("set", {})
    bisections = {b["name"]: b for b in spec.get("bisection", [])}
    print(f"base scenario: {base}, settings: {settings or 'none'}")
    print(f"{'bisection':16s} {'mode':14s} {'rest COM x':>11s} {'margin to edge':>19s} "
          f"{'threshold':>10s} {'threshold / margin':>19s}")
    for row in rows:
        mode, threshold = row["mode"], float(row["threshold"])
        group = bisections.get(row.get("bisection"), {})
        s = load_scenario(group.get("base") or base)
        for setting, value in {**settings, **group.get("set", {})}.items():
            set_scenario_value(s, setting, value)
        t = impact_time(s)
        s.duration_s = t - 0.01
        logs = simulate(build_diagram(s, estimator_mode=mode), s.duration_s, progress=False).logs
        window = logs["t"] > t - 0.2
        x_com = float(logs["com_B"][0][window].mean())
        forward = s.impact.direction == "back"  # the push drives the COM toward the toes
        margin = FOOT_TOE - x_com if forward else FOOT_HEEL + x_com
        edge = "toe" if forward else "heel"
        print(f"{row.get('bisection', ''):16s} {mode:14s} {100 * x_com:+8.2f} cm "
              f"{100 * margin:9.2f} cm ({edge}) {threshold:7.3f} m/s "
              f"{threshold / margin:13.1f} 1/s")
    return 0


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("csv", nargs="?",
                        help="a thresholds.csv of an impact study (the default study's)")
    args = parser.parse_args()
    sys.exit(main(*([args.csv] if args.csv else [])))

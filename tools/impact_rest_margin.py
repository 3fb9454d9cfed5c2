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

Several CSVs can be given; ``--plot FILE.png`` then draws every row's threshold against its
margin, with the lines of constant rate through the origin (``docs/figures/
impact_limit_vs_heel_margin.png``: ``python tools/impact_rest_margin.py
docs/studies/impact_threshold/thresholds.csv
docs/studies/impact_threshold_hydroelastic/thresholds.csv
docs/studies/impact_springs/thresholds.csv docs/studies/impact_sag/thresholds.csv --plot
docs/figures/impact_limit_vs_heel_margin.png``).
"""

import csv
import json
import sys
from pathlib import Path

import matplotlib
import matplotlib.text
import matplotlib.transforms
import numpy as np

from slopebal_drake.diagram import build_diagram
from slopebal_drake.experiments import impact_time
from slopebal_drake.robot.model import FOOT_HEEL, FOOT_TOE
from slopebal_drake.run import simulate
from slopebal_drake.scenario import load_scenario
from slopebal_drake.sweep import set_scenario_value

DEFAULT_CSV = Path(__file__).resolve().parents[1] / "docs/studies/impact_threshold/thresholds.csv"


def study_spec(path: str | Path) -> dict:
    """The ``study.json`` beside a thresholds.csv (empty if there is none)."""
    spec_path = Path(path).with_name("study.json")
    return json.loads(spec_path.read_text()) if spec_path.is_file() else {}


def rest_margins(path: str | Path) -> list[dict]:
    """One row per bisection and mode of the study behind ``path`` (its thresholds.csv): the
    resting COM x [m] before the strike, the margin to the edge the push drives it toward [m],
    the threshold [m/s], and which study, bisection, mode and edge."""
    rows = list(csv.DictReader(open(path)))
    spec = study_spec(path)
    base, settings = spec.get("base", "experiment_I"), spec.get("set", {})
    bisections = {b["name"]: b for b in spec.get("bisection", [])}
    out = []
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
        out.append({"study": spec.get("name", Path(path).parent.name),
                    "bisection": row.get("bisection", ""), "mode": mode, "x_com": x_com,
                    "margin": margin, "edge": "toe" if forward else "heel",
                    "threshold": threshold, "contact": s.contact,
                    "robot_variant": s.robot_variant})
    return out


# Candidate label offsets [points] from the marker, tried in order (right, then left, then
# further out).  matplotlib has no label placement of its own and the few points here do not
# warrant a dependency (adjustText) for it.
_LABEL_OFFSETS = [(4, -9), (4, 3), (-4, -9), (-4, 3), (4, -17), (4, 11), (-4, -17), (-4, 11),
                  (14, -3), (-14, -3), (4, -25), (4, 19), (-4, -25), (-4, 19)]


def place_labels(ax, labels, obstacles=()) -> list:
    """Annotate ``(text, x, y)`` points of ``ax`` so no label overlaps another, a marker (the
    labelled points' and ``obstacles``, ``(x, y)`` in data units) or the legend: each label
    takes the first offset of :data:`_LABEL_OFFSETS` whose box is free (the last one if none
    is), with a thin leader line once it is moved off the first two.  Returns the
    annotations."""
    fig = ax.figure
    renderer = fig.canvas.get_renderer()
    r = 4.5  # a marker's half width [px] (s=40 at the figure's dpi)
    centres = [ax.transData.transform((x, y))
               for x, y in [(x, y) for _t, x, y in labels] + list(obstacles)]
    legend = ax.get_legend()
    placed = [legend.get_window_extent(renderer)] if legend else []
    out = []
    for text, x, y in sorted(labels, key=lambda row: (-row[2], row[1])):
        own = ax.transData.transform((x, y))
        others = [matplotlib.transforms.Bbox.from_extents(px - r, py - r, px + r, py + r)
                  for px, py in centres if abs(px - own[0]) + abs(py - own[1]) > 0.5]
        others += placed
        for k, (dx, dy) in enumerate(_LABEL_OFFSETS):
            ann = ax.annotate(text, (x, y), xytext=(dx, dy), textcoords="offset points",
                              fontsize=6, ha="left" if dx > 0 else "right",
                              arrowprops=None if k < 2 else
                              {"arrowstyle": "-", "lw": 0.4, "color": "0.5"})
            # the text's own box (an Annotation's includes its leader line), 3 px of padding
            ann.update_positions(renderer)
            box = matplotlib.text.Text.get_window_extent(ann, renderer).padded(3.0)
            if k == len(_LABEL_OFFSETS) - 1 or not any(box.overlaps(b) for b in others):
                break
            ann.remove()
        placed.append(box)
        out.append(ann)
    return out


def plot(rows: list[dict], path: str | Path) -> None:
    """Threshold against margin, one marker per study (filled: logic; open: the other modes),
    point contact and the hydroelastic pads apart, and the lines of constant rate."""
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True)
    markers = ["o", "s", "^", "D", "v", "P"]
    studies = list(dict.fromkeys(r["study"] for r in rows))
    labels_of, points_of = {}, {}
    for ax, contact in zip(axes, ("point", "hydroelastic"), strict=True):
        labels = labels_of[ax] = []
        points_of[ax] = [(100 * r["margin"], r["threshold"]) for r in rows
                         if r["contact"] == contact]
        for k, study in enumerate(studies):
            for logic in (True, False):
                sel = [r for r in rows if r["study"] == study and r["contact"] == contact
                       and (r["mode"] == "logic") == logic]
                if not sel:
                    continue
                ax.scatter([100 * r["margin"] for r in sel], [r["threshold"] for r in sel],
                           marker=markers[k % len(markers)], s=40, color=f"C{k}",
                           facecolors=f"C{k}" if logic else "none",
                           label=f"{study}, {'logic' if logic else 'other modes'}")
                if logic:
                    labels += [(r["bisection"], 100 * r["margin"], r["threshold"]) for r in sel]
        margins = np.linspace(0.0, 7.0, 2)
        for rate, style in ((10.0, ":"), (15.0, "--"), (20.0, "-.")):
            ax.plot(margins, rate * margins / 100.0, style, color="0.5", lw=0.8)
            x = min(6.95, 100.0 * 1.3 / rate)  # where the line is still inside the axes
            ax.annotate(f"{rate:g} 1/s", (x, rate * x / 100.0), fontsize=7, color="0.4",
                        ha="right", va="bottom")
        ax.axhline(1.15, color="k", lw=0.8)
        ax.annotate("paper's impact, 1.15 m/s", (0.2, 1.16), fontsize=7)
        ax.set_xlim(3.5, 7.0)
        ax.set_ylim(0.3, 1.35)
        ax.set_xlabel("resting COM to the heel edge before the strike [cm]")
        ax.set_title(f"{contact} contact")
        ax.grid(alpha=0.3)
        if ax.collections:
            ax.legend(fontsize=6, loc="upper left")
    axes[0].set_ylabel("largest impact speed survived [m/s]")
    fig.suptitle("Experiment I's limit against the heel margin (series-elastic robot; "
                 "bisections of the committed studies)", fontsize=9)
    fig.tight_layout()
    for ax, labels in labels_of.items():  # after the layout, which moves the axes
        place_labels(ax, labels, points_of[ax])
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(paths=(DEFAULT_CSV,), plot_path: str | Path | None = None) -> int:
    rows = []
    for path in paths:
        spec = study_spec(path)
        print(f"{path}: base scenario {spec.get('base', 'experiment_I')}, settings: "
              f"{spec.get('set') or 'none'}")
        print(f"{'bisection':16s} {'mode':14s} {'rest COM x':>11s} {'margin to edge':>19s} "
              f"{'threshold':>10s} {'threshold / margin':>19s}")
        for r in rest_margins(path):
            print(f"{r['bisection']:16s} {r['mode']:14s} {100 * r['x_com']:+8.2f} cm "
                  f"{100 * r['margin']:9.2f} cm ({r['edge']}) {r['threshold']:7.3f} m/s "
                  f"{r['threshold'] / r['margin']:13.1f} 1/s")
            rows.append(r)
    if plot_path is not None:
        plot([r for r in rows if r["edge"] == "heel"], plot_path)
        print(f"wrote {plot_path}")
    return 0


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("csv", nargs="*",
                        help="thresholds.csv files of impact studies (the default study's)")
    parser.add_argument("--plot", metavar="FILE", default=None,
                        help="also draw threshold against margin into FILE (.png)")
    args = parser.parse_args()
    sys.exit(main(args.csv or [DEFAULT_CSV], args.plot))

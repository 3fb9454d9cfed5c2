"""Figure of the ``impact_springs`` study: each variant's impact limit against the springs' scale.

``python tools/impact_springs_plot.py [STUDY_DIR] [RIGID_THRESHOLDS_CSV]`` reads the study's
``thresholds.csv`` (default: the copy committed in ``docs/studies/impact_springs``) and the rigid
robot's limits from the ``impact_gains`` study (its ``rigid_Kd400_Bd120`` rows), and writes
``STUDY_DIR/threshold_vs_spring_scale.png``: for the ``all_x*`` bisections (every spring scaled),
the largest speed survived and the smallest that fell, per estimator mode, on a log scale of the
multiplier; the rigid robot's limits and the paper's 1.15 m/s as horizontal lines; the
other bisections (one group, legs and waist, every spring on the hydroelastic pads) as
markers at their scale.
"""

import csv
import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_STUDY = ROOT / "docs/studies/impact_springs"
DEFAULT_RIGID = ROOT / "docs/studies/impact_gains/thresholds.csv"
PAPER_SPEED = 1.15  # [m/s], Experiment I (paper_notes.md)
COLORS = {"logic": "tab:blue", "always_update": "tab:red"}
MARKERS = {"legs": "s", "waist": "^", "legs_waist": "D", "pads_all": "v"}
LABELS = {"legs": "legs only", "waist": "waist only", "legs_waist": "legs and waist",
          "pads_all": "every spring, hydroelastic pads"}


def main(study_dir: str | Path = DEFAULT_STUDY, rigid_csv: str | Path = DEFAULT_RIGID) -> int:
    study_dir = Path(study_dir)
    rows = list(csv.DictReader(open(study_dir / "thresholds.csv")))
    rigid = {r["mode"]: float(r["threshold"]) for r in csv.DictReader(open(rigid_csv))
             if r["bisection"].startswith("rigid")}
    fig, ax = plt.subplots(figsize=(10.5, 4.8))
    for mode, color in COLORS.items():
        pts = []
        for r in rows:
            match = re.fullmatch(r"(\w+?)_x(\d+(?:\.\d+)?)", r["bisection"])
            if r["mode"] != mode or not match:
                continue
            group, scale = match.group(1), float(match.group(2))
            survived, fell = float(r["threshold"]), float(r["first_failure"])
            if group == "all":
                pts.append((scale, survived, fell))
            else:
                ax.plot(scale, survived, MARKERS.get(group, "o"), color=color, mfc="none",
                        label=f"{mode}, {LABELS.get(group, group)}")
        pts.sort()
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color=color,
                label=f"{mode}, every spring (largest survived)")
        ax.fill_between([p[0] for p in pts], [p[1] for p in pts], [p[2] for p in pts],
                        color=color, alpha=0.2)
        if mode in rigid:
            ax.axhline(rigid[mode], color=color, ls=":", lw=1,
                       label=f"{mode}, rigid robot ({rigid[mode]:.3f} m/s)")
    ax.axhline(PAPER_SPEED, color="k", ls="--", lw=1, label="the paper's impact, 1.15 m/s")
    ax.set_xscale("log", base=2)
    scales = sorted({float(m.group(1)) for r in rows
                     if (m := re.search(r"_x(\d+(?:\.\d+)?)$", r["bisection"]))})
    ax.set_xticks(scales, [f"{s:g}" for s in scales])
    ax.set_xlabel("spring stiffness / data sheet's (legs and waist 395.46, arms 120 N m/rad)")
    ax.set_ylabel("impact speed [m/s]")
    ax.set_title("Experiment I: largest impact survived vs the series-elastic springs")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    out = study_dir / "threshold_vs_spring_scale.png"
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))

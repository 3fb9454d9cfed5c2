"""The paper's experiments end to end: build, simulate, measure, plot, compare with the paper.

:func:`run_scenario` runs one scenario (once per estimator mode listed in
``compare_estimator_modes``) and writes into ``out_dir``:

- ``metrics.json``: always ``fell``, ``fall_time_s``, ``duration_s``, ``realtime_factor``,
  ``scenario`` (the full resolved scenario), plus the experiment's own numbers (see
  :func:`experiment_kind`), the paper's numbers under ``paper``, and run metadata;
- ``logs_<mode>.npz``: every recorded channel;
- PNG figures redrawing the paper's (Fig. 8, 10, 11, and the surfboard).

Files are written atomically (temporary file, then rename).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import subprocess
import tempfile
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from pydrake.systems.framework import System

from slopebal_drake import faults
from slopebal_drake import metrics as mt
from slopebal_drake.diagram import build_diagram
from slopebal_drake.run import RunResult, simulate
from slopebal_drake.scenario import BoardScenario, Scenario, validate

# The board motion ramps in over [start, start + ramp_in]; metrics use what follows.
EXPERIMENT_KINDS = ("impact", "slope", "surfboard", "stand")


def experiment_kind(s: Scenario) -> str:
    """``impact`` (Exp. I), ``surfboard`` (Exp. III, with the bottle), ``slope`` (Exp. II-like:
    the board moves), or ``stand``."""
    if s.impact.enabled:
        return "impact"
    if s.bottle.enabled:
        return "surfboard"
    moves = any(
        a.offset_deg or a.sinusoids or a.ramp_to_deg is not None
        for a in (s.board.roll, s.board.pitch)
    )
    return "slope" if moves else "stand"


def metrics_window_start(s: Scenario) -> float:
    """First time [s] the experiment's metrics look at: after the board's ramp-in."""
    return s.board.start_s + s.board.ramp_in_s


def _write_atomic(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; results are meant to be shared
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_json(path: Path, data: dict) -> None:
    """Write ``data`` as indented JSON, atomically."""
    def write(tmp):
        with open(tmp, "w") as f:
            json.dump(data, f, indent=2, default=_jsonable)
            f.write("\n")
    _write_atomic(path, write)


def write_npz(path: Path, logs: dict) -> None:
    """Write the logs as a compressed ``.npz``, atomically."""
    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **logs)
    _write_atomic(path, write)


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")


def run_metadata(s: Scenario) -> dict:
    """Versions, seed, git commit and whether the checkout had uncommitted changes to tracked
    files (``git_dirty``; both None outside a git checkout), for reproducibility."""
    from importlib.metadata import version

    commit = dirty = None

    def git(*args) -> subprocess.CompletedProcess:
        return subprocess.run(["git", *args], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=5)

    try:
        commit = git("rev-parse", "HEAD").stdout.strip() or None
        if commit is not None:
            status = git("status", "--porcelain", "--untracked-files=no")
            dirty = bool(status.stdout.strip()) if status.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        pass
    return {
        "slopebal_drake": version("slopebal_drake"),
        "drake": version("drake"),
        "numpy": np.__version__,
        "python": platform.python_version(),
        "git_commit": commit,
        "git_dirty": dirty,
        "seed": s.seed,
    }


def _mode_metrics(kind: str, s: Scenario, result: RunResult, loop) -> dict:
    logs = result.logs
    t0 = metrics_window_start(s)
    out = {}
    if not logs["t"].size:
        return out
    if kind == "impact":
        t_impact = impact_time(s)
        out = mt.impact_metrics(logs, t_impact, result.fell)
        out["impact_time_s"] = t_impact
    elif kind in ("slope", "surfboard") and logs["t"][-1] <= t0:
        # The run ended (or fell) before the window the metrics are taken over: none of them.
        out = {"metrics_window_start_s": t0}
    elif kind == "slope":
        out = mt.slope_metrics(logs, t0)
    elif kind == "surfboard":
        out = mt.surfboard_metrics(logs, t0, tray_half_size=loop.bottle.tray_half_size)
    if kind in ("slope", "surfboard") and "metrics_window_start_s" not in out:
        out["metrics_window_s"] = [t0, float(logs["t"][-1])]  # [s], up to the end or the fall
    out["ik_failures"] = int(logs["ik_failures"][0][-1])
    out.update(faults.fault_metrics(logs))
    return out


def impact_time(s: Scenario) -> float:
    """Time [s] the bob reaches the impact angle (:func:`slopebal_drake.props.strike_time`)."""
    from slopebal_drake.props import strike_time

    return strike_time(s.impact)


def summarise(kind: str, per_mode: dict, s: Scenario, results: dict) -> dict:
    """Combine the per-mode metrics into the ``metrics.json`` layout."""
    first = next(iter(results.values()))
    data = {
        "scenario": dataclasses.asdict(s),
        "kind": kind,
        "fell": any(r.fell for r in results.values()),
        "fall_time_s": min((r.fall_time_s for r in results.values() if r.fall_time_s is not None),
                           default=None),
        "duration_s": s.duration_s,
        "simulated_s": {m: r.sim_time_s for m, r in results.items()},
        "realtime_factor": float(np.median([r.realtime_factor for r in results.values()])),
        "errors": {m: r.error for m, r in results.items() if r.error},
        "metadata": run_metadata(s),
        "paper": {},
    }
    paper_key = {"impact": "experiment_I", "slope": "experiment_II",
                 "surfboard": "experiment_III"}.get(kind)
    if paper_key:
        data["paper"] = mt.PAPER[paper_key]
    if kind == "impact":
        data["variants"] = {m: {**per_mode[m], "fall_time_s": results[m].fall_time_s}
                            for m in per_mode}
    else:
        data.update(per_mode[next(iter(per_mode))])
        data["estimator_mode"] = next(iter(per_mode))
    del first
    return data


def comparison_rows(data: dict) -> list[tuple[str, str, str]]:
    """Rows ``(quantity, this run, paper)`` for the printed table and the README.

    A metric the run did not produce (it ended, or fell, before the metrics window) shows as
    ``-``, with a row saying why.
    """
    def rng(x, unit, fmt=".3f"):
        return f"({x[0]:{fmt}}, {x[1]:{fmt}}) {unit}" if x is not None else "-"

    def num(d, key, unit, fmt=".2f"):
        x = d.get(key)
        return f"{x:{fmt}} {unit}" if x is not None else "-"

    def gate_row(d) -> list:
        """The estimator's gate over the metrics window: how often it held its estimate."""
        x = d.get("gate_closed_fraction")
        return [] if x is None else [("gate closed (estimate held)", f"{100 * x:.1f} % of samples",
                                      "-")]

    def slip_row(d) -> list:
        """How far a foot slid on the board over the run (metrics.max_foot_slip)."""
        x = d.get("max_foot_slip_m")
        return [] if x is None else [("foot slip on the board (max)", f"{1e3 * x:.2f} mm", "-")]

    kind = data["kind"]
    rows = []
    errors = data.get("errors") or {}

    def stopped(mode) -> str | None:
        """'stopped by a solver error at t = X s' for a mode whose run the solver ended: its
        logs (and so ``fell``) cover only the time before."""
        if mode not in errors:
            return None
        return f"stopped by a solver error at t = {data['simulated_s'][mode]:.2f} s"
    scale = data["scenario"].get("spring_scale", {})
    if any(v != 1.0 for v in scale.values()):  # a what-if robot: say so before its numbers
        factors = ", ".join(f"{g} x{v:g}" for g, v in scale.items())
        rows.append(("robot springs (data sheet x)", factors, "COMAN's (x1)"))
    default = BoardScenario().friction  # the data sheet's
    friction = data["scenario"].get("board", {}).get("friction", default)
    if friction != default:  # a board other than the data sheet's: say so before its numbers
        rows.append(("sole-board friction", f"{friction:g}",
                     f"{default} (data sheet's Gazebo value)"))
    sag = data["scenario"].get("controller", {}).get("sag_compensation", {})
    if sag.get("enabled"):  # a what-if block in the loop: not the paper's controller
        rows.append(("spring-sag compensation",
                     f"on (time constant {sag['time_constant_s']:g} s, gain {sag['gain']:g})",
                     "none (the paper's)"))
    if data.get("replaced_blocks"):  # a user's block in the loop: not the paper's controller
        blocks = ", ".join(f"{b} = {cls}" for b, cls in data["replaced_blocks"].items())
        rows.append(("replaced controller blocks", blocks, "the paper's"))
    fell = str(data["fell"])
    if kind != "impact" and errors:  # fell is judged on the logs up to the error only
        fell = f"{fell} ({stopped(next(iter(errors)))})"  # one mode unless an impact
    if kind == "impact":
        for mode, v in data["variants"].items():
            rec = v.get("recovery_time_s")
            if stopped(mode):
                outcome = stopped(mode)
            elif v.get("fell"):
                outcome = "falls"
            elif v.get("reached_impact") is False:
                outcome = f"run ended before the impact (t = {v.get('impact_time_s', 0.0):.2f} s)"
            else:
                outcome = f"recovers in {rec:.2f} s" if rec is not None else "stands, not recovered"
            rows.append((f"{mode}: outcome", outcome, data["paper"].get(mode, "-")))
            rows.append((f"{mode}: max |alpha_est| error",
                         num(v, "max_alpha_est_error_deg", "deg"), "-"))
            rows.append((f"{mode}: max foot tilt", num(v, "max_foot_tilt_deg", "deg"), "-"))
            if v.get("strike_impulse_n_s") is not None:
                rows.append((f"{mode}: impulse on the robot (strike + 0.3 s)",
                             num(v, "strike_impulse_n_s", "N s"), "-"))
            if v.get("final_waist_pitch_offset_deg") is not None:  # the bob's lean, see metrics
                rows.append((f"{mode}: settled waist pitch - initial",
                             num(v, "final_waist_pitch_offset_deg", "deg"), "-"))
                rows.append((f"{mode}: bob leaning on the torso at the end",
                             num(v, "bob_lean_force_n", "N"), "-"))
            if v.get("settling_time_s") is not None:  # the band around where it settled
                rows.append((f"{mode}: settling time (within 1 deg of the settled pitch)",
                             num(v, "settling_time_s", "s"), "-"))
            if v.get("sway_iae_deg_s") is not None:  # no band: the sway's area
                rows.append((f"{mode}: sway, integral of |pitch - settled pitch|",
                             num(v, "sway_iae_deg_s", "deg s"), "-"))
    elif kind == "slope":
        p = data["paper"]
        rows += [
            ("fell", fell, "False"),
            ("mean |d alpha_y^filter/dt|", num(data, "mean_abs_alpha_rate_deg_s", "deg/s"),
             f"{p['mean_abs_alpha_rate_deg_s']} deg/s"),
            ("true mean |d board pitch/dt|",
             num(data, "true_mean_abs_board_rate_deg_s", "deg/s"), "10 deg/s (14 deg p-p, 2.8 s)"),
            ("x_cop range (F/T)", rng(data.get("cop_x_range_m"), "m"),
             rng(p["cop_x_range_m"], "m", ".2f")),
            ("waist pitch range", rng(data.get("waist_pitch_range_deg"), "deg", ".2f"),
             rng(p["waist_pitch_range_deg"], "deg", ".0f")),
            ("alpha_y rms error", num(data, "alpha_rms_error_deg", "deg"), "-"),
        ]
        rows += gate_row(data) + slip_row(data)
    elif kind == "surfboard":
        upright = data.get("bottle_upright")
        rows += [
            ("fell", fell, "False"),
            ("bottle upright", "-" if upright is None else str(upright), "True"),
            ("bottle max tilt (in the window)", num(data, "bottle_max_tilt_deg", "deg"), "-"),
            ("waist roll range", rng(data.get("waist_roll_range_deg"), "deg", ".2f"), "level"),
            ("waist pitch range", rng(data.get("waist_pitch_range_deg"), "deg", ".2f"),
             "level"),
        ]
        rows += gate_row(data) + slip_row(data)
    else:
        rows.append(("fell", fell, "-"))
    window = data.get("metrics_window_start_s")
    if window is not None:
        rows.append(("metrics", f"none: the run ended before the window ({window:g} s on)", "-"))
    span = data.get("metrics_window_s")
    if span is not None:  # a short run's numbers cover less of the motion than the paper's
        rows.append(("metrics over", f"{span[0]:g}-{span[1]:.3f} s ({span[1] - span[0]:.3f} s "
                     "logged)", "after the ramp-in"))
    for mode, d in (data["variants"].items() if kind == "impact" else [(None, data)]):
        held = [f"{block} {r['ticks']} ticks from {r['first_time_s']:.2f} s"
                for block, r in d.get("faults", {}).items() if r.get("ticks")]
        if held:  # blocks that held their outputs on a non-finite input, or failed IK solves
            label = "faults (held ticks)" if mode is None else f"{mode}: faults (held ticks)"
            rows.append((label, "; ".join(held), "-"))
    for mode, message in errors.items():  # the solver's own words, cut to one table cell
        label = f"{mode}: solver error" if kind == "impact" or len(errors) > 1 else "solver error"
        rows.append((label, message if len(message) <= 100 else message[:97] + "...", "-"))
    rows.append(("real-time factor", f"{data['realtime_factor']:.2f}", "-"))
    return rows


def format_table(rows) -> str:
    """A plain-text table of ``comparison_rows``, columns as in the README: quantity, paper,
    this run."""
    header = ("quantity", "paper", "this run")
    rows = [(quantity, paper, this_run) for quantity, this_run, paper in rows]
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(3)]
    line = "  ".join("-" * w for w in widths)
    out = ["  ".join(str(h).ljust(w) for h, w in zip(header, widths, strict=True)), line]
    out += ["  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(out)


#: The figure files :func:`make_plots` writes, by the paper's figure they redraw (``fig12``: the
#: surfboard's own figure, which the paper does not have).
FIGURES = {"fig8": "fig8_impact.png", "fig10": "fig10_inclination.png",
           "fig11": "fig11_cop_attitude.png", "fig12": "fig12_surfboard.png"}

#: The files a run writes into its folder (``run_scenario``, the stand demo): a run first removes
#: any of these an earlier run left there, so that the folder holds one run's outputs only.
RUN_OUTPUTS = ("metrics.json", "logs_*.npz", *FIGURES.values(), "replay.html", "replay_*.html",
               "stand.png")


class StaleOutputsWarning(UserWarning):
    """A run's folder held outputs of an earlier run; they were removed."""


def remove_previous_outputs(out_dir: Path | str,
                            patterns: Sequence[str] = RUN_OUTPUTS) -> list[Path]:
    """Remove the files matching ``patterns`` (default :data:`RUN_OUTPUTS`) from ``out_dir``
    (not its subfolders), with one :class:`StaleOutputsWarning` naming them; returns the
    removed paths.  Other files are left alone."""
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        return []
    removed = sorted({f for pattern in patterns for f in out_dir.glob(pattern) if f.is_file()})
    for f in removed:
        f.unlink()
    if removed:
        names = ", ".join(f.name for f in removed)
        warnings.warn(f"removed {len(removed)} output(s) of an earlier run from {out_dir}: "
                      f"{names}", StaleOutputsWarning, stacklevel=2)
    return removed


def run_scenario(s: Scenario, out_dir: Path | str, *, progress: bool = True,
                 plots: bool = True, html: bool = False,
                 replace: Mapping[str, Callable[[], System]] | None = None) -> dict:
    """Run the scenario (once per compared estimator mode) and write its results.

    With ``html``, also writes ``replay.html`` (``replay_<mode>.html`` for the second and later
    estimator modes): an offline Meshcat replay of the run.  ``replace`` swaps controller
    blocks for your own systems (``{block name: factory}``, see
    :func:`slopebal_drake.diagram.build_diagram`); ``metrics.json`` then names them under
    ``replaced_blocks`` (with an estimator replaced, the estimator mode only labels the run).

    Outputs an earlier run left in ``out_dir`` (:data:`RUN_OUTPUTS`) are removed first, with a
    :class:`StaleOutputsWarning`: the folder then holds this run's only.

    Returns:
        The ``metrics.json`` content.
    """
    validate(s)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    kind = experiment_kind(s)
    modes = s.compare_estimator_modes or [s.controller.estimator_mode]
    results, per_mode, loops = {}, {}, {}
    for mode in modes:
        loop = build_diagram(s, estimator_mode=mode, replay=html, replace=replace)
        if mode == modes[0]:  # after the first build: a refused replacement removes nothing
            remove_previous_outputs(out_dir)
        result = simulate(loop, s.duration_s, progress=progress, label=f"{s.name} [{mode}]")
        if html:
            name = "replay.html" if mode == modes[0] else f"replay_{mode}.html"
            loop.replay.write_html(out_dir / name)
        results[mode], loops[mode] = result, loop
        per_mode[mode] = _mode_metrics(kind, s, result, loop)
        write_npz(out_dir / f"logs_{mode}.npz", result.logs)
    data = summarise(kind, per_mode, s, results)
    if replace:
        ctrl = loops[modes[0]].controller.diagram
        data["replaced_blocks"] = {n: type(ctrl.GetSubsystemByName(n)).__name__ for n in replace}
    write_json(out_dir / "metrics.json", data)
    if plots:
        make_plots(kind, {m: r.logs for m, r in results.items()}, s, out_dir, per_mode)
    return data


def make_plots(kind: str, logs_by_mode: dict, s: Scenario, out_dir: Path, per_mode: dict) -> list:
    """Write the experiment's figures; returns their paths."""
    # Imported here, not at the top: matplotlib takes 1.3 s to import, and a sweep's worker
    # processes run scenarios without plotting.
    from slopebal_drake import plotting

    paths = []
    first = next(iter(logs_by_mode.values()))
    if not first["t"].size:
        return paths
    if kind == "impact":
        t_imp = next(iter(per_mode.values())).get("impact_time_s")
        fig = plotting.fig8_impact(logs_by_mode, region=s.controller.cop_region,
                                  t_impact=t_imp, name=s.name, direction=s.impact.direction)
        paths.append(out_dir / FIGURES["fig8"])
        plotting.save(fig, paths[-1])
    if kind in ("slope", "surfboard", "stand"):
        fig = plotting.fig10_inclination(first, t_start=metrics_window_start(s), name=s.name)
        paths.append(out_dir / FIGURES["fig10"])
        plotting.save(fig, paths[-1])
        # The paper reports Fig. 11's ranges for Experiment II only: no bands for the others.
        bands = {} if kind == "slope" else {"paper_cop": None, "paper_pitch": None}
        fig = plotting.fig11_cop_attitude(first, name=s.name, **bands)
        paths.append(out_dir / FIGURES["fig11"])
        plotting.save(fig, paths[-1])
    if kind == "surfboard":
        fig = plotting.fig_surfboard(first, name=s.name)
        paths.append(out_dir / FIGURES["fig12"])
        plotting.save(fig, paths[-1])
    return paths

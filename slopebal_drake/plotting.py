"""Figures that redraw the paper's plots from a run's logs (see :mod:`slopebal_drake.metrics`).

Every function takes logs (mappings of channel name to array) and returns a matplotlib Figure;
none of them touches a Drake system.
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from slopebal_drake.metrics import PAPER  # noqa: E402
from slopebal_drake.scenario import POLYGON_X, ControllerScenario  # noqa: E402

DEG = 180.0 / math.pi
#: The paper's firm-contact region [x-, x+, y-, y+] in B [m] (the scenario's default): Fig. 8
#: draws it unless the caller passes the run's own ``controller.cop_region``.
PAPER_REGION = tuple(ControllerScenario().cop_region)


def _shade_gate(ax, log):
    """Shade where the logic gate was closed (estimate held)."""
    t, gate = log["t"], log["gate"][0]
    ax.fill_between(t, 0, 1, where=gate < 0.5, transform=ax.get_xaxis_transform(),
                    color="0.85", step="mid", label="estimate held (gate closed)")


#: The F/T COP is drawn only while the feet carry at least this fraction of the vertical force
#: they carry most of the run (its upper quartile; the first sample reads 0, before the plant's
#: first step): with the feet unloaded (a fall) ``x_cop = -tau_y / f_z`` runs off to metres and
#: would squash the trace.
COP_MIN_LOAD_FRACTION = 0.1


def _loaded_cop(log) -> np.ndarray:
    """``p_cop`` (2, N) with NaN where ``f_z`` is below :data:`COP_MIN_LOAD_FRACTION` of its
    upper quartile (no ``f_z`` channel: unchanged)."""
    cop = np.array(log["p_cop"], dtype=float)
    if "f_z" in log and np.size(log["f_z"]):
        f_z = np.asarray(log["f_z"])[0]
        cop[:, f_z < COP_MIN_LOAD_FRACTION * np.percentile(f_z, 75)] = np.nan
    return cop


def fig8_impact(logs_by_mode: dict, region=PAPER_REGION, t_impact: float | None = None,
                name: str = "Experiment I", direction: str = "front"):
    """Paper Fig. 8: foot vs estimated inclination and the COP, one column per estimator mode;
    with the ``bob_push`` channel a third row: the impulse the bob has given the robot and the
    force it pushes with (the strike, then its lean on the torso).  The COP is drawn only while
    the feet are loaded (:data:`COP_MIN_LOAD_FRACTION`), with the firm-contact ``region``
    ``[x-, x+, y-, y+]`` [m, in B] whose x bounds gate the estimator (pass the run's
    ``controller.cop_region``) and the support polygon's x edges.  ``name`` heads the figure.
    ``direction`` is the run's ``impact.direction``: the impulse and force are drawn along the
    push (-x for a strike on the front, +x from behind), so that both rise from 0."""
    if direction not in ("front", "back"):
        raise ValueError(f"direction must be 'front' or 'back' (got {direction!r})")
    # bob_push holds f_x and J_x in W; the bob pushes toward -x from the front, +x from behind
    sign, toward = (-1.0, "-x") if direction == "front" else (1.0, "+x")
    modes = list(logs_by_mode)
    rows = 3 if all("bob_push" in log for log in logs_by_mode.values()) else 2
    fig, axes = plt.subplots(rows, len(modes), figsize=(6 * len(modes), 3.25 * rows),
                             sharex=True, squeeze=False)
    for col, mode in enumerate(modes):
        log = logs_by_mode[mode]
        t = log["t"]
        ax = axes[0, col]
        _shade_gate(ax, log)
        ax.plot(t, log["alpha_foot"][1] * DEG, label=r"$\alpha_y^{foot}$")
        ax.plot(t, log["alpha_est"][1] * DEG, "--", label=r"$\alpha_y^{est}$")
        ax.plot(t, log["board_angles"][1] * DEG, "k:", label="true board pitch")
        ax.set_ylabel("inclination [deg]")
        ax.set_title(f"{mode}")
        ax.legend(loc="best", fontsize=8)
        ax = axes[1, col]
        cop = _loaded_cop(log)
        ax.plot(t, cop[0], label=r"$x_{cop}$ (F/T)")
        ax.plot(t, cop[1], label=r"$y_{cop}$ (F/T)")
        for i, bound in enumerate(region[:2]):
            ax.axhline(bound, color="C0", lw=0.8, ls=":",
                       label="firm region, x" if i == 0 else None)
        ax.axhline(POLYGON_X[0], color="k", lw=0.8, label="support polygon, x")
        ax.axhline(POLYGON_X[1], color="k", lw=0.8)
        ax.set_ylabel("COP in B [m]")
        ax.legend(loc="best", fontsize=8)
        if rows == 3:
            ax = axes[2, col]
            push = log["bob_push"]
            ax.plot(t, sign * push[1], "C3", label=f"impulse on the robot, {toward} [N s]")
            ax.set_ylabel("impulse [N s]")
            twin = ax.twinx()
            twin.plot(t, np.clip(sign * push[0], 0.0, 10.0), "C7", lw=0.8,
                      label=f"bob's force, {toward} [N] (clipped at 10)")
            twin.set_ylabel("force [N]")
            lines = ax.get_lines() + twin.get_lines()
            ax.legend(lines, [line.get_label() for line in lines], loc="upper left", fontsize=8)
        axes[-1, col].set_xlabel("time [s]")
        if t_impact is not None:
            for row, a in enumerate(axes[:, col]):
                a.axvline(t_impact, color="r", lw=0.8, ls="--",
                          label="strike" if row == 0 else None)
            axes[0, col].legend(loc="best", fontsize=8)
    fig.suptitle(f"{name}: foot/estimated inclination and COP (cf. paper Fig. 8)")
    fig.tight_layout()
    return fig


def fig10_inclination(log: dict, t_start: float | None = None, name: str = "Experiment II"):
    """Paper Fig. 10: the filtered estimate of the sagittal inclination and its rate.

    ``t_start``: the metrics window's start, drawn as a dashed line if the log reaches it;
    ``name``: the run named in the title."""
    t = log["t"]
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    ax = axes[0]
    if "gate" in log:  # where the estimate was held: the rate's chatter when the gate toggles
        for a in axes:
            _shade_gate(a, log)
    ax.plot(t, log["board_angles"][1] * DEG, "k:", label="true board pitch")
    ax.plot(t, log["alpha_filter"][1] * DEG, label=r"$\alpha_y^{filter}$")
    ax.set_ylabel("inclination [deg]")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1]
    ax.plot(t, log["alpha_filter_dot"][1] * DEG, label=r"$\dot\alpha_y^{filter}$")
    ax.set_ylabel("rate [deg/s]")
    ax.set_xlabel("time [s]")
    ax.legend(loc="best", fontsize=8)
    if t_start is not None and t.size and t_start <= t[-1]:
        for i, a in enumerate(axes):
            a.axvline(t_start, color="0.5", lw=0.8, ls="--",
                      label="metrics from here (after the ramp-in)" if i == 0 else None)
        axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{name}: estimated inclination and its rate (cf. paper Fig. 10)")
    fig.tight_layout()
    return fig


def fig11_cop_attitude(log: dict,
                       paper_cop=PAPER["experiment_II"]["cop_x_range_m"],
                       paper_pitch=PAPER["experiment_II"]["waist_pitch_range_deg"],
                       name: str = "Experiment II"):
    """Paper Fig. 11: x_cop [m, in B] and the waist attitude [deg, in W], with the ranges the
    paper reports for Experiment II shaded (``paper_cop``, ``paper_pitch``; ``None`` draws no
    band: the paper gives these for Experiment II only).  ``name`` heads the figure."""
    t = log["t"]
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    ax = axes[0]
    ax.plot(t, log["p_cop"][0], label=r"$x_{cop}$ (F/T)")
    ax.plot(t, log["p_cop_true"][0], lw=0.8, alpha=0.7, label=r"$x_{cop}$ (simulator contact)")
    if paper_cop is not None:
        ax.axhspan(*paper_cop, color="C2", alpha=0.12, label="paper's range (Exp. II)")
    ax.axhline(POLYGON_X[0], color="k", lw=0.8)
    ax.axhline(POLYGON_X[1], color="k", lw=0.8, label="support polygon")
    ax.set_ylabel("COP x in B [m]")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1]
    ax.plot(t, log["pelvis_rpy"][1] * DEG, label="waist pitch")
    ax.plot(t, log["pelvis_rpy"][0] * DEG, label="waist roll")
    if paper_pitch is not None:
        ax.axhspan(*paper_pitch, color="C2", alpha=0.12, label="paper's pitch range (Exp. II)")
    ax.set_ylabel("waist attitude in W [deg]")
    ax.set_xlabel("time [s]")
    ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"{name}: COP and body attitude (cf. paper Fig. 11)")
    fig.tight_layout()
    return fig


def fig_surfboard(log: dict, name: str = "Experiment III"):
    """Experiment III: board angles, waist attitude and bottle tilt.  ``name`` heads the
    figure."""
    t = log["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(t, log["board_angles"][0] * DEG, label="board roll")
    axes[0].plot(t, log["board_angles"][1] * DEG, label="board pitch")
    axes[0].plot(t, log["alpha_filter"][0] * DEG, "--", label=r"$\alpha_x^{filter}$")
    axes[0].plot(t, log["alpha_filter"][1] * DEG, "--", label=r"$\alpha_y^{filter}$")
    axes[0].set_ylabel("[deg]")
    axes[0].legend(loc="best", fontsize=8, ncol=2)
    axes[1].plot(t, log["pelvis_rpy"][0] * DEG, label="waist roll")
    axes[1].plot(t, log["pelvis_rpy"][1] * DEG, label="waist pitch")
    axes[1].axhspan(-4, 4, color="C2", alpha=0.12, label="±4 deg")
    axes[1].set_ylabel("waist in W [deg]")
    axes[1].legend(loc="best", fontsize=8)
    axes[2].plot(t, log["bottle_tilt"][0] * DEG, label="bottle tilt")
    axes[2].axhline(20, color="r", lw=0.8, ls="--", label="20 deg: fallen")
    axes[2].set_ylabel("[deg]")
    axes[2].set_xlabel("time [s]")
    axes[2].legend(loc="best", fontsize=8)
    fig.suptitle(f"{name}: the surfboard with a bottle on the waist (cf. paper Fig. 12)")
    fig.tight_layout()
    return fig


def save(fig, path) -> None:
    """Write ``fig`` as a PNG and close it."""
    fig.savefig(path, dpi=110)
    plt.close(fig)

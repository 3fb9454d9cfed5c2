"""Stability margins, closed-loop eigenvalues, plots and stability maps of a discrete loop.

Everything here takes a discrete linear open loop: a Drake ``LinearSystem`` (e.g. from
:func:`slopebal_drake.analysis.linearization.discrete_linearization`), a python-control
``StateSpace``, or a tuple ``(A, B, C, D, dt)``; the margins themselves come from
python-control (``control.stability_margins`` for the classical margins, ``control.disk_margins``
for the disk-based ones), not from code written here.

Loop convention.  The open loop ``G`` is the system obtained by breaking the loop at one input
(for the balance controller: the admittance's torque input, i.e. the F/T feedback): input
``u`` = the signal the controller receives, output ``y`` = what the loop would feed it.  The
physical loop closes with ``u = feedback_sign * y`` (``+1``: a plain wire).  python-control's
margins assume negative feedback, so the loop transfer is ``L = -feedback_sign * G`` and the
closed loop is ``feedback(L, 1)`` (poles of ``A - B (I + D)^-1 C`` for ``L``).

Units: frequencies in rad/s (python-control scales discrete systems by ``dt``), gain margin
in dB, phase margin in degrees, delay margin in ms.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import control
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

LoopLike = object  # LinearSystem | control.StateSpace | tuple (A, B, C, D, dt)


def as_state_space(system: LoopLike) -> control.StateSpace:
    """A discrete python-control ``StateSpace`` from a Drake LinearSystem, StateSpace or tuple.

    Raises:
        ValueError: if the system is continuous (``dt`` is 0 or None).
    """
    if isinstance(system, control.StateSpace):
        ss = system
    elif isinstance(system, tuple | list):
        A, B, C, D, dt = system
        ss = control.ss(np.atleast_2d(A), np.atleast_2d(B), np.atleast_2d(C), np.atleast_2d(D), dt)
    else:  # pydrake LinearSystem (A(), B(), C(), D(), time_period())
        ss = control.ss(system.A(), system.B(), system.C(), system.D(), system.time_period())
    if not ss.dt:
        raise ValueError("margins: the system must be discrete (dt > 0)")
    return ss


def loop_transfer(open_loop: LoopLike, *, feedback_sign: float = 1.0) -> control.StateSpace:
    """The loop transfer ``L = -feedback_sign * G`` in python-control's negative-feedback form."""
    G = as_state_space(open_loop)
    return control.ss(G.A, G.B, -feedback_sign * G.C, -feedback_sign * G.D, G.dt)


def with_delay(L: LoopLike, periods: int) -> control.StateSpace:
    """``L`` in series with ``periods`` samples of pure delay ``z^-d`` on its input (SISO)."""
    L = as_state_space(L)
    d = int(periods)
    if d <= 0:
        return L
    if L.ninputs != 1:
        raise ValueError("with_delay: SISO loops only")
    A = np.eye(d, k=-1)
    B = np.zeros((d, 1))
    B[0, 0] = 1.0
    C = np.zeros((1, d))
    C[0, -1] = 1.0
    delay = control.ss(A, B, C, np.zeros((1, 1)), L.dt)
    return control.series(delay, L)


def closed_loop_matrix(L: LoopLike) -> np.ndarray:
    """State matrix of ``feedback(L, 1)``: ``A - B (I + D)^-1 C`` (numpy; for fast maps)."""
    L = as_state_space(L)
    m = L.D.shape[0]
    return L.A - L.B @ np.linalg.solve(np.eye(m) + L.D, L.C)


def closed_loop_eigenvalues(L: LoopLike) -> np.ndarray:
    """Poles of the closed loop ``control.feedback(L, 1)`` (complex, in z)."""
    return np.asarray(control.feedback(as_state_space(L), 1).poles())


def max_abs_eig(L: LoopLike) -> float:
    """Largest closed-loop ``|z|`` (< 1: asymptotically stable)."""
    return float(np.abs(np.linalg.eigvals(closed_loop_matrix(L))).max())


#: A python-control phase crossing below this frequency [rad/s] is taken for the DC one and
#: replaced by :func:`edge_phase_crossings`' exact value (its polynomial route finds z = 1 only
#: approximately, its sampled route not at all).
DC_CROSSING_RAD_S = 1e-3


def loop_value(L: LoopLike, z: complex) -> complex:
    """``L(z) = C (z I - A)^-1 B + D`` of a SISO loop (a linear solve, any order)."""
    L = as_state_space(L)
    n = L.A.shape[0]
    x = np.linalg.solve(z * np.eye(n) - L.A, L.B[:, 0])
    return complex(L.C[0] @ x + L.D[0, 0])


def edge_phase_crossings(L: LoopLike) -> list[tuple[float, float]]:
    """``(gm, w)`` for the phase crossings at the ends of the frequency axis: ``z = 1``
    (``w = 0``) and ``z = -1`` (Nyquist, ``w = pi / dt``), where ``L`` is real; each counts
    where ``L < 0`` (the negative real axis, ``gm = 1 / |L|``).

    A gain margin is read where the Nyquist curve crosses the negative real axis.  At the two
    ends the curve starts or stops on the real axis instead of crossing it, so neither a sign
    change of the phase on a grid (python-control's route for sampled responses) nor a
    bracketed root can find it; yet a loop whose static gain is negative (gravity: a positive
    feedback at DC, as here) is destabilised by a gain of ``1 / |L(1)|``, which puts a
    closed-loop pole at ``z = 1``.  ``L`` with a pole at ``z = +-1`` has no finite value there
    and no entry.
    """
    L = as_state_space(L)
    out = []
    for z, w in ((1.0, 0.0), (-1.0, math.pi / L.dt)):
        try:
            value = loop_value(L, z)
        except np.linalg.LinAlgError:
            continue
        if math.isfinite(abs(value)) and value.real < 0.0 and abs(value) > 0.0:
            out.append((1.0 / abs(value), w))
    return out


def closest_gain_margin(gms, wpcs, L: LoopLike) -> tuple[float, float]:
    """python-control's rule over its crossings ``gms`` at ``wpcs`` [rad/s] and the edge
    crossings of :func:`edge_phase_crossings`: the ``gm`` closest to 1 (``min |log gm|``) and its
    frequency; ``(inf, nan)`` without any.  Crossings python-control reports below
    :data:`DC_CROSSING_RAD_S` are dropped for the exact one at ``z = 1``."""
    pairs = [(float(g), float(w)) for g, w in zip(np.atleast_1d(gms), np.atleast_1d(wpcs),
                                                   strict=True)
             if float(w) >= DC_CROSSING_RAD_S and 0.0 < float(g) and math.isfinite(float(g))]
    pairs += edge_phase_crossings(L)
    if not pairs:
        return math.inf, math.nan
    return min(pairs, key=lambda gw: abs(math.log(gw[0])))


@dataclass(frozen=True)
class Margins:
    """Classical margins of a loop transfer ``L`` (negative feedback), from python-control.

    Attributes:
        gain_margin_db: the gain margin at the phase crossover whose gain is closest to 0 dB
            (python-control's rule), ``20 log10(gm)`` [dB], over python-control's crossings and
            the two at the ends of the frequency axis, ``z = 1`` and ``z = -1``
            (:func:`edge_phase_crossings`, which python-control misses); ``inf`` without phase
            crossover.
        phase_margin_deg: python-control's phase margin [deg] (the gain crossover with the
            smallest ``|pm|``).
        delay_margin_ms: smallest added pure delay that destabilises a stable loop [ms]:
            ``min_k (pm_k mod 360 deg) / w_k`` over all gain crossovers ``w_k``; 0 if the closed
            loop is already unstable; ``inf`` without gain crossover.
        max_abs_eig: largest closed-loop ``|z|``.
        stable: ``max_abs_eig < 1``.
        gain_crossover_rad_s: frequency of the reported phase margin [rad/s] (nan if none).
        phase_crossover_rad_s: frequency of the reported gain margin [rad/s] (0 for the
            static crossing at ``z = 1``; nan if none).
        delay_crossover_rad_s: frequency of the crossover that sets the delay margin [rad/s].
        disk_margin: python-control's balanced disk margin ``alpha = 1 / max_w |(S - T) / 2|``
            (``S = 1 / (1 + L)``, ``T = L / (1 + L)``, skew 0), on :func:`margin_omega`
            refined near its peak; 0 if the closed loop is unstable (the disk margin
            presupposes a stable loop).  Unlike the
            classical margins it does not depend on which crossover is read or on how a phase
            is wrapped.
        disk_gain_margin_db: the loop stays stable for any gain in ``[1/g, g]`` [dB of g],
            ``g = (2 + alpha) / (2 - alpha)``, *together with* any phase change within
            ``disk_phase_margin_deg``.
        disk_phase_margin_deg: ``2 atan(alpha / 2)`` [deg]: any phase change (lead or lag) of
            that size, together with a gain change within the disk gain margin, is tolerated.
    """

    gain_margin_db: float
    phase_margin_deg: float
    delay_margin_ms: float
    max_abs_eig: float
    stable: bool
    gain_crossover_rad_s: float
    phase_crossover_rad_s: float
    delay_crossover_rad_s: float
    disk_margin: float = math.nan
    disk_gain_margin_db: float = math.nan
    disk_phase_margin_deg: float = math.nan

    def as_dict(self) -> dict:
        """JSON-safe dict (non-finite numbers become None)."""
        out = {}
        for key, value in asdict(self).items():
            if isinstance(value, bool):
                out[key] = value
            else:
                value = float(value)
                out[key] = value if math.isfinite(value) else None
        return out


def margin_omega(dt: float, n: int = 3000) -> np.ndarray:
    """Log-spaced frequencies [rad/s] from 1e-3 rad/s to just below Nyquist (``pi / dt``)."""
    return np.geomspace(1e-3, 0.9999 * math.pi / dt, n)


def disk_margins(L: LoopLike, *, omega=None, stable: bool | None = None,
                 response=None) -> tuple[float, ...]:
    """``(disk_margin, disk_gain_margin_db, disk_phase_margin_deg)`` of ``L`` from python-control
    (``control.disk_margins``, balanced: skew 0), over ``omega`` [rad/s] (default
    :func:`margin_omega`) refined near its peak; all 0 if the closed loop is unstable
    (``stable`` False, or ``max_abs_eig(L) >= 1`` when not given).  ``response``: ``L`` on
    ``omega`` (SISO, complex), if the caller has it (it only locates the peak)."""
    L = as_state_space(L)
    if stable is None:
        stable = max_abs_eig(L) < 1.0
    if not stable:
        return 0.0, 0.0, 0.0
    omega = margin_omega(L.dt) if omega is None else np.asarray(omega, float)
    omega = _refined_near_peak(L, omega, response)
    dm, dgm, dpm = control.disk_margins(L, omega, skew=0.0)
    return float(dm), float(dgm), float(dpm)


def _refined_near_peak(L: control.StateSpace, omega: np.ndarray, response=None,
                       n: int = 2001) -> np.ndarray:
    """``omega`` with ``n`` more points between the neighbours of its sample where
    ``|S - 1/2|`` (the balanced disk margin's ``1 / alpha``) peaks: a lightly damped resonance
    is narrower than a log grid's spacing, and on the grid alone the disk margin came out
    0.55 % too large (above the classical gain margin, which it cannot exceed) on the reduced
    model at damping ratio 0.3."""
    if omega.size < 3:
        return omega
    if response is None:
        response = L(np.exp(1j * omega * L.dt))
    Lz = np.asarray(response).reshape(-1)
    k = int(np.argmax(np.abs(1.0 / (1.0 + Lz) - 0.5)))
    lo, hi = omega[max(k - 1, 0)], omega[min(k + 1, omega.size - 1)]
    return np.union1d(omega, np.linspace(lo, hi, n))


def compute_margins(L: LoopLike) -> Margins:
    """Gain, phase and delay margins and the closed-loop spectral radius of ``L``.

    Args:
        L: the loop transfer in negative-feedback form (see :func:`loop_transfer`).

    Returns:
        :class:`Margins`.
    """
    L = as_state_space(L)
    _gm, pm, _sm, _wpc, wgc, _wms = control.stability_margins(L)
    gms, pms, _sms, wpcs, wgcs, _wmss = control.stability_margins(L, returnall=True)
    rho = max_abs_eig(L)
    stable = rho < 1.0
    gm, wpc = closest_gain_margin(gms, wpcs, L)
    gain_margin_db = 20.0 * math.log10(gm) if math.isfinite(gm) else math.inf
    delay_margin_s, w_delay = math.inf, math.nan
    pms, wgcs = np.atleast_1d(pms), np.atleast_1d(wgcs)
    for pm_k, w_k in zip(pms, wgcs, strict=True):
        if not (w_k > 0 and math.isfinite(pm_k)):
            continue
        delay_k = math.radians(float(pm_k) % 360.0) / float(w_k)
        if delay_k < delay_margin_s:
            delay_margin_s, w_delay = delay_k, float(w_k)
    if not stable:
        delay_margin_s = 0.0
    dm, dgm, dpm = disk_margins(L, stable=stable)
    return Margins(
        gain_margin_db=gain_margin_db,
        phase_margin_deg=float(pm) if math.isfinite(float(pm)) else math.inf,
        delay_margin_ms=1e3 * delay_margin_s,
        max_abs_eig=rho,
        stable=bool(stable),
        gain_crossover_rad_s=float(wgc) if np.isfinite(wgc) else math.nan,
        phase_crossover_rad_s=float(wpc) if np.isfinite(wpc) else math.nan,
        delay_crossover_rad_s=w_delay,
        disk_margin=dm,
        disk_gain_margin_db=dgm,
        disk_phase_margin_deg=dpm,
    )


# ---- figures -----------------------------------------------------------------------------------


def _omega_grid(L: control.StateSpace, n: int = 2000) -> np.ndarray:
    return np.logspace(-1.0, math.log10(0.999 * math.pi / L.dt), n)


def bode_figure(L: LoopLike, *, omega: np.ndarray | None = None, title: str = "") -> plt.Figure:
    """Bode plot of ``L`` (magnitude [dB], phase [deg] vs frequency [rad/s], up to Nyquist)."""
    L = as_state_space(L)
    omega = _omega_grid(L) if omega is None else np.asarray(omega)
    resp = L.frequency_response(omega)
    m = compute_margins(L)
    return bode_figure_from_response(
        omega, np.asarray(resp.complex).reshape(-1),
        gain_crossovers=[m.gain_crossover_rad_s], phase_crossover=m.phase_crossover_rad_s,
        title=f"{title}\nGM {m.gain_margin_db:.3g} dB, PM {m.phase_margin_deg:.3g} deg, "
              f"DM {m.delay_margin_ms:.3g} ms, max|z| {m.max_abs_eig:.6f}")


def bode_figure_from_response(omega: np.ndarray, values: np.ndarray, *,
                              gain_crossovers=(), phase_crossover: float = math.nan,
                              title: str = "") -> plt.Figure:
    """Bode plot of sampled loop values ``L(e^{j w T})`` at ``omega`` [rad/s]: magnitude [dB]
    and unwrapped phase [deg] with the -180 + 360 k lines, the gain crossovers (where the
    phase margin is read) and the phase crossover (gain margin) marked; non-finite ones are
    skipped."""
    mag = np.abs(values)
    phase = np.degrees(np.unwrap(np.angle(values)))
    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    axes[0].semilogx(omega, 20 * np.log10(mag))
    axes[0].axhline(0.0, color="k", lw=0.8)
    axes[0].set_ylabel("|L| [dB]")
    axes[1].semilogx(omega, phase)
    lo, hi = float(phase.min()), float(phase.max())
    for k in range(math.floor((lo + 180.0) / 360.0), math.ceil((hi + 180.0) / 360.0) + 1):
        axes[1].axhline(-180.0 + 360.0 * k, color="k", lw=0.6, ls=":")
    axes[1].set_ylim(lo - 20.0, hi + 20.0)
    axes[1].set_ylabel("phase L [deg]")
    axes[1].set_xlabel("frequency [rad/s]")
    lines = [(w, "C1", "gain crossover (PM)") for w in gain_crossovers]
    lines.append((phase_crossover, "C2", "phase crossover (GM)"))
    labelled = set()
    for w, color, label in lines:
        if not math.isfinite(w):
            continue
        for ax in axes:
            first = ax is axes[0] and label not in labelled
            ax.axvline(w, color=color, lw=0.8, ls="--", label=label if first else None)
        labelled.add(label)
    if labelled:
        axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def nyquist_figure(L: LoopLike, *, title: str = "", radius: float = 3.0) -> plt.Figure:
    """Nyquist plot of ``L(e^{j w T})``, ``w`` from 0 to Nyquist and mirrored, with -1 marked.

    The view is clipped to ``|s| <= radius`` (open-loop poles on the unit circle, e.g. an
    undamped compliant plant, send the curve to infinity).
    """
    L = as_state_space(L)
    omega = np.concatenate([[1e-3], _omega_grid(L, 6000)])
    z = np.exp(1j * omega * L.dt)
    values = np.array([complex(np.asarray(L(zk)).reshape(-1)[0]) for zk in z])
    return nyquist_figure_from_response(values, title=title, radius=radius)


def nyquist_figure_from_response(values: np.ndarray, *, title: str = "",
                                 radius: float = 3.0) -> plt.Figure:
    """Nyquist plot of sampled loop values ``L(e^{j w T})`` for ``w >= 0`` (mirrored for
    ``w < 0``), with -1 and the unit circle marked and the view clipped to ``|s| <= radius``."""
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(values.real, values.imag, "C0", label="L, w > 0")
    ax.plot(values.real, -values.imag, "C0--", lw=0.8, label="L, w < 0")
    ax.plot([-1.0], [0.0], "r+", ms=12, mew=2, label="-1")
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(np.cos(t), np.sin(t), color="0.7", lw=0.6)
    ax.set_xlim(-radius, radius)
    ax.set_ylim(-radius, radius)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def eigenvalue_figure(L: LoopLike, *, title: str = "", zoom: float | None = 0.25) -> plt.Figure:
    """Closed-loop eigenvalues (and open-loop poles) with the unit circle; right: a zoom at 1."""
    L = as_state_space(L)
    cl = np.linalg.eigvals(closed_loop_matrix(L))
    ol = np.linalg.eigvals(L.A)
    ncols = 2 if zoom else 1
    fig, axes = plt.subplots(1, ncols, figsize=(6 * ncols, 5.5), squeeze=False)
    t = np.linspace(0, 2 * np.pi, 400)
    for j, ax in enumerate(axes[0]):
        ax.plot(np.cos(t), np.sin(t), "k", lw=0.8)
        ax.plot(ol.real, ol.imag, "x", color="0.5", label="open-loop poles")
        ax.plot(cl.real, cl.imag, "o", mfc="none", color="C3", label="closed-loop eigenvalues")
        ax.set_aspect("equal")
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        if j == 1:
            ax.set_xlim(1 - zoom, 1 + 0.2 * zoom)
            ax.set_ylim(-0.6 * zoom, 0.6 * zoom)
            ax.set_title("zoom near z = 1")
    axes[0][0].legend(loc="lower left", fontsize=8)
    axes[0][0].set_title(f"{title}  max|z| = {np.abs(cl).max():.6f}")
    fig.tight_layout()
    return fig


# ---- stability maps ----------------------------------------------------------------------------


def stability_map(
    loop_factory: Callable[[float, float], LoopLike],
    x_values: Sequence[float],
    y_values: Sequence[float],
) -> np.ndarray:
    """Closed-loop ``max |z|`` over a grid.

    Args:
        loop_factory: ``(x, y) -> L`` (the loop transfer, negative-feedback form), e.g.
            ``(K_d, B_d)`` or ``(B_d, delay_periods)``.
        x_values: first parameter values (columns).
        y_values: second parameter values (rows).

    Returns:
        array (len(y_values), len(x_values)) of ``max |z|``.
    """
    rho = np.empty((len(y_values), len(x_values)))
    for i, y in enumerate(y_values):
        for j, x in enumerate(x_values):
            rho[i, j] = max_abs_eig(loop_factory(x, y))
    return rho


def stability_map_figure(
    x_values: Sequence[float],
    y_values: Sequence[float],
    rho: np.ndarray,
    *,
    xlabel: str,
    ylabel: str,
    title: str = "",
    vlines: Sequence[tuple[float, str]] = (),
    curves: Sequence[tuple[np.ndarray, np.ndarray, str]] = (),
    points: Sequence[tuple[float, float, str]] = (),
) -> plt.Figure:
    """``log10(max |z|)`` as an image with the stability boundary ``max |z| = 1`` in black.

    Args:
        x_values, y_values, rho: as from :func:`stability_map`.
        xlabel, ylabel, title: labels.
        vlines: ``(x, label)`` vertical lines (e.g. ``K_d = K_s``).
        curves: ``(x, y, label)`` lines (e.g. a damping-ratio curve).
        points: ``(x, y, label)`` markers (e.g. the paper's gains).
    """
    x, y = np.asarray(x_values, float), np.asarray(y_values, float)
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    data = np.log10(np.clip(rho, 1e-6, None))
    lim = max(1e-4, float(np.nanmax(np.abs(np.clip(data, -0.01, 0.01)))))
    mesh = ax.pcolormesh(x, y, data, shading="nearest", cmap="RdBu_r", vmin=-lim, vmax=lim)
    fig.colorbar(mesh, ax=ax, label="log10 max|z|  (> 0: unstable)")
    if np.nanmin(rho) < 1.0 < np.nanmax(rho):
        ax.contour(x, y, rho, levels=[1.0], colors="k", linewidths=1.5)
    for xv, label in vlines:
        ax.axvline(xv, color="k", ls="--", lw=1.0)
        ax.annotate(label, (xv, y[-1]), xytext=(3, -12), textcoords="offset points", fontsize=8)
    for cx, cy, label in curves:
        ax.plot(cx, cy, "g-.", lw=1.2, label=label)
    for px, py, label in points:
        ax.plot([px], [py], "k*", ms=12, label=label)
    ax.set_xlim(x[0], x[-1])
    ax.set_ylim(y[0], y[-1])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title + "  (black: max|z| = 1)")
    if curves or points:
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return fig


# ---- the reduced model (Fig. 3), per axis ------------------------------------------------------


def reduced_loop_transfer(params, *, sensing_delay_periods: int = 0, method: str = "autodiff"):
    """Loop transfer of the reduced model, from the Drake diagram broken at ``tau_in``.

    ``method="closed_form"`` uses :func:`~slopebal_drake.analysis.reduced_model.
    closed_form_state_space` (any gains, e.g. ``K_d >= K_s``); the others are those of
    :func:`~slopebal_drake.analysis.reduced_model.linearize_reduced`.
    """
    from slopebal_drake.analysis import reduced_model as rm

    if method == "closed_form":
        G = rm.closed_form_state_space(
            params, sensing_delay_periods=sensing_delay_periods, open_loop=True
        )
    else:
        G = rm.linearize_reduced(
            params, sensing_delay_periods=sensing_delay_periods, open_loop=True, method=method
        )
    return loop_transfer(G, feedback_sign=+1.0)


def run_reduced_margins(out_dir: str | Path, *, grid: int = 61) -> dict:
    """Margins of the reduced model per axis, and its plots, written to ``out_dir``.

    Sagittal: the paper's 110 N m/rad, 50 N m s/rad; lateral: 225, 135 (with that axis'
    ``K_s``, see :class:`~slopebal_drake.analysis.reduced_model.ReducedModelParams`).  The loop is
    linearised from the Drake diagram (AutoDiffXd of the one-period map) and broken at the
    admittance's torque input.

    Files: ``reduced_<axis>_{bode,nyquist,eigenvalues}.png``,
    ``reduced_<axis>_map_Kd_Bd.png`` (log axes, K_d up to 1.5 K_s, closed form: the Drake block
    rejects K_d >= K_s) and ``reduced_<axis>_map_delay.png`` (B_d x added sensing delay, 0 to
    10 samples).

    Args:
        out_dir: folder for the PNGs (created).
        grid: points per axis of the K_d x B_d map.

    Returns:
        ``{"sagittal": {...}, "lateral": {...}}``, each with ``gain_margin_db``,
        ``phase_margin_deg``, ``delay_margin_ms``, ``max_abs_eig`` (the ``reduced`` entry of
        ``margins.json``) plus ``stable``, crossover frequencies, the gains and ``K_s``, and
        the fast mode that decides stability (:func:`~slopebal_drake.analysis.reduced_model.
        fast_mode`: ``fast_mode_growth_rate_per_s``, ``fast_mode_frequency_hz``; and its
        closed form for small ``T``, ``fast_mode_growth_rate_asymptote_per_s``).
    """
    from slopebal_drake.analysis import reduced_model as rm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result = {}
    for axis in ("y", "x"):
        name = rm.AXIS_NAMES[axis]
        p = rm.ReducedModelParams.paper(axis)
        L = reduced_loop_transfer(p)
        m = compute_margins(L)
        entry = m.as_dict()
        entry.update(K_d=p.K_d, B_d=p.B_d, K_s=p.K_s, I=p.I, damping_ratio=p.damping_ratio)
        fast, fast_pred = rm.fast_mode(p), rm.fast_mode_asymptote(p)
        entry.update(
            fast_mode_growth_rate_per_s=fast.growth_rate_per_s,
            fast_mode_frequency_hz=fast.frequency_rad_s / (2.0 * math.pi),
            fast_mode_growth_rate_asymptote_per_s=fast_pred.growth_rate_per_s,
        )
        result[name] = entry
        label = f"reduced {name} (K_d {p.K_d:g}, B_d {p.B_d:g}, K_s {p.K_s:g})"
        for kind, fig in (
            ("bode", bode_figure(L, title=label)),
            ("nyquist", nyquist_figure(L, title=label)),
            ("eigenvalues", eigenvalue_figure(L, title=label)),
        ):
            fig.savefig(out / f"reduced_{name}_{kind}.png", dpi=110)
            plt.close(fig)
        fig = reduced_gain_map_figure(p, grid=grid)
        fig.savefig(out / f"reduced_{name}_map_Kd_Bd.png", dpi=110)
        plt.close(fig)
        fig = reduced_delay_map_figure(p, grid=grid)
        fig.savefig(out / f"reduced_{name}_map_delay.png", dpi=110)
        plt.close(fig)
    return result


def reduced_gain_map(params, K_d_values, B_d_values, *, sensing_delay_periods: int = 0):
    """``max |z|`` of the reduced loop over ``K_d x B_d`` (closed form), rows = B_d."""

    def factory(K_d, B_d):
        return reduced_loop_transfer(
            params.replace(K_d=K_d, B_d=B_d),
            sensing_delay_periods=sensing_delay_periods,
            method="closed_form",
        )

    return stability_map(factory, K_d_values, B_d_values)


def reduced_gain_map_figure(params, *, grid: int = 61) -> plt.Figure:
    """The K_d x B_d stability map of the reduced model (log axes), K_d up to 1.5 K_s."""
    K_d = np.geomspace(min(params.K_d, params.K_s) / 5.0, 1.5 * params.K_s, grid)
    B_d = np.geomspace(1.0, 3.0 * max(params.B_d, math.sqrt(K_d[-1] * params.I)), grid)
    rho = reduced_gain_map(params, K_d, B_d)
    fig = stability_map_figure(
        K_d,
        B_d,
        rho,
        xlabel="K_d [N m/rad]",
        ylabel="B_d [N m s/rad]",
        title=f"reduced {params.axis}-axis, K_s {params.K_s:g}, I {params.I:.3g}",
        vlines=[(params.K_s, "K_d = K_s")],
        curves=[(K_d, np.sqrt(K_d * params.I), "damping ratio 0.5")],
        points=[(params.K_d, params.B_d, "paper gains")],
    )
    ax = fig.axes[0]
    ax.set_xscale("log")
    ax.set_yscale("log")
    return fig


def reduced_delay_map_figure(params, *, grid: int = 61, max_delay: int = 10) -> plt.Figure:
    """``max |z|`` over B_d x added sensing delay (0..max_delay samples), K_d fixed."""
    B_d = np.linspace(0.0, 3.0 * max(params.B_d, math.sqrt(params.K_d * params.I)), grid)[1:]
    delays = np.arange(0, max_delay + 1)

    def factory(b, d):
        return reduced_loop_transfer(
            params.replace(B_d=b), sensing_delay_periods=int(d), method="closed_form"
        )

    rho = stability_map(factory, B_d, delays)
    return stability_map_figure(
        B_d,
        delays,
        rho,
        xlabel="B_d [N m s/rad]",
        ylabel="added sensing delay [samples of T]",
        title=f"reduced {params.axis}-axis, K_d {params.K_d:g}",
        points=[(params.B_d, 0.0, "paper gains")],
    )


#: The files ``slopebal margins`` writes into its folder (:func:`run_reduced_margins`, and
#: ``full_robot.run_full_margins`` unless ``--skip-full``): the command first removes any an
#: earlier run left there, so that a reduced-only run does not leave an older full-robot
#: section in ``margins.json`` or its figures beside the new ones.
MARGIN_OUTPUTS = ("margins.json", "reduced_*.png", "full_*.png")


def write_margins_json(out_dir: str | Path, **sections: dict) -> Path:
    """Merge ``sections`` (e.g. ``reduced=...``, ``full=...``) into ``out_dir/margins.json``."""
    path = Path(out_dir) / "margins.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    data = json.loads(path.read_text()) if path.exists() else {}
    data.update(sections)
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    return path

"""Metrics of a run, computed from its recorded logs (never from inside the systems).

A run's log is a mapping of channel name to array, with ``t`` (N,) the sample times [s] and
every other channel of shape (k, N).  Channels used here (all recorded by
:func:`slopebal_drake.diagram.build_diagram`):

========================  =====  ================================================================
channel                   size   meaning
========================  =====  ================================================================
``board_angles``          2      true board [roll, pitch] = true ``[alpha_x, alpha_y]`` [rad]
``alpha_est``             2      controller's estimate (eq. 20) [rad]
``alpha_foot``            2      foot inclination (eq. 19) [rad]
``gate``                  1      1 while the COP is inside the firm region (eq. 21)
``alpha_filter``          2      filtered estimate [rad]
``alpha_filter_dot``      2      its rate [rad/s]
``p_cop``                 2      COP in B from the F/T sensors (eq. 16) [m]
``p_cop_true``            2      COP in B from the simulator's contact forces [m]
``pelvis_rpy``            3      true waist (pelvis) roll, pitch, yaw in W [rad]
``pelvis_height``         1      true pelvis height above the world origin [m]
``foot_tilt``             2      true tilt of the left and right sole relative to the board [rad]
``bottle_tilt``           1      bottle axis vs world vertical [rad] (Experiment III)
``bottle_offset``         1      bottle's horizontal distance from the tray centre [m] (Exp. III)
``feet_board``            6      true left and right sole points (under the F/T frames) in the
                                 board frame [m]
``bob_push``              4      the bob's x force on the robot [N], its integral [N s], the
                                 pendulum's angle [rad] and rate [rad/s] (Exp. I only)
========================  =====  ================================================================
"""

from __future__ import annotations

import math

import numpy as np

DEG = 180.0 / math.pi

# What the paper reports (Sec. III), the reference column of every comparison table.
PAPER = {
    "experiment_I": {
        "logic": "recovers",
        "always_update": "falls",
    },
    "experiment_II": {
        "mean_abs_alpha_rate_deg_s": 9.5,
        "cop_x_range_m": (-0.04, 0.11),
        "waist_pitch_range_deg": (-7.0, 3.0),
    },
    "experiment_III": {
        "bottle_upright": True,
    },
}


def _window(t: np.ndarray, t0: float, t1: float | None = None) -> np.ndarray:
    mask = t >= t0
    if t1 is not None:
        mask &= t <= t1
    if not mask.any():
        raise ValueError(f"no samples in the window [{t0}, {t1}] s (log covers "
                         f"[{t[0] if t.size else 'nan'}, {t[-1] if t.size else 'nan'}] s)")
    return mask


def value_range(x: np.ndarray) -> list[float]:
    """``[min, max]`` of a 1-D array, as plain floats."""
    return [float(np.min(x)), float(np.max(x))]


def slope_metrics(log: dict, t_start: float) -> dict:
    """Experiment II's numbers, over ``t >= t_start`` (after the board's ramp-in).

    Returns:
        ``cop_x_range_m`` (F/T-measured x_cop), ``cop_x_range_true_m`` (simulator contact COP),
        ``waist_pitch_range_deg``, ``mean_abs_alpha_rate_deg_s`` (mean |d alpha_y^filter / dt|),
        ``true_mean_abs_board_rate_deg_s`` (mean |d board pitch / dt|, by differentiating the
        logged true angle), ``alpha_rms_error_deg`` (filtered estimate vs true board pitch), and
        ``gate_closed_fraction`` (see :func:`gate_closed_fraction`) and ``max_foot_slip_m``
        (:func:`max_foot_slip`, over the whole run).
    """
    t = log["t"]
    w = _window(t, t_start)
    board_pitch = log["board_angles"][1]
    board_rate = np.gradient(board_pitch, t)
    return {
        "cop_x_range_m": value_range(log["p_cop"][0][w]),
        "cop_x_range_true_m": value_range(log["p_cop_true"][0][w]),
        "waist_pitch_range_deg": value_range(log["pelvis_rpy"][1][w] * DEG),
        "mean_abs_alpha_rate_deg_s": float(np.mean(np.abs(log["alpha_filter_dot"][1][w])) * DEG),
        "true_mean_abs_board_rate_deg_s": float(np.mean(np.abs(board_rate[w])) * DEG),
        "alpha_rms_error_deg": float(
            np.sqrt(np.mean((log["alpha_filter"][1][w] - board_pitch[w]) ** 2)) * DEG
        ),
        "gate_closed_fraction": gate_closed_fraction(log, w),
        "max_foot_slip_m": max_foot_slip(log),
    }


def max_foot_slip(log: dict) -> float | None:
    """How far either foot slid on the board over the whole run [m]: the largest distance, in
    the board's plane (its x and y), of a foot's sole point (on the sole plane, under its F/T
    frame) from where it stood at the first sample.  ``None`` if the log has no
    ``feet_board`` channel.  A foot that tips about a sole edge by phi moves that point by
    about d phi^2 / 2 (d its distance from that edge, 6-13 cm: 1-2 mm at 10 deg), and one
    that falls over moves it far, so a fall reads as a large slip."""
    if "feet_board" not in log:
        return None
    feet = log["feet_board"]
    return float(max(np.max(np.hypot(feet[k] - feet[k, 0], feet[k + 1] - feet[k + 1, 0]))
                     for k in (0, 3)))


def gate_closed_fraction(log: dict, window: np.ndarray) -> float | None:
    """Fraction of the logged samples in ``window`` (a boolean mask over ``log["t"]``) at which
    the estimator's ``gate`` was closed (below 0.5): the COP outside the firm region, so the
    logic held its estimate (eq. 21).  ``None`` if the log has no ``gate`` channel.  It is read
    at the loggers' period (5 ms by default), so a closure shorter than one sample can be
    missed."""
    if "gate" not in log:
        return None
    return float(np.mean(log["gate"][0][window] < 0.5))


def surfboard_metrics(log: dict, t_start: float, *, max_tilt_deg: float = 20.0,
                      tray_half_size: float = 0.07) -> dict:
    """Experiment III's numbers over ``t >= t_start`` (the surfboard motion after its ramp-in).

    ``bottle_upright`` is True when the bottle never tilted past ``max_tilt_deg`` and its centre
    never left the tray (horizontal distance from the tray centre below ``tray_half_size``) over
    the whole run.  ``bottle_max_tilt_deg`` and ``bottle_max_offset_m`` [deg, m] are the largest
    tilt from the vertical and distance from the tray centre over the window, the response to the
    surfboard; ``bottle_max_tilt_whole_run_deg`` includes the start, where the bottle rocks on
    its tray while the robot settles from its rest pose into the closed loop's (2.8 deg at
    0.3 s in ``experiment_III``, on the level board).  ``gate_closed_fraction`` is the
    window's, and ``max_foot_slip_m`` the whole run's, as in :func:`slope_metrics`.
    """
    t = log["t"]
    w = _window(t, t_start)
    tilt = log["bottle_tilt"][0] * DEG
    offset = log["bottle_offset"][0]
    return {
        "bottle_upright": bool(np.max(tilt) < max_tilt_deg and np.max(offset) < tray_half_size),
        "bottle_max_tilt_deg": float(np.max(tilt[w])),
        "bottle_max_offset_m": float(np.max(offset[w])),
        "bottle_max_tilt_whole_run_deg": float(np.max(tilt)),
        "waist_roll_range_deg": value_range(log["pelvis_rpy"][0][w] * DEG),
        "waist_pitch_range_deg": value_range(log["pelvis_rpy"][1][w] * DEG),
        "alpha_rms_error_deg": [
            float(np.sqrt(np.mean((log["alpha_filter"][i][w] - log["board_angles"][i][w]) ** 2))
                  * DEG)
            for i in range(2)
        ],
        "gate_closed_fraction": gate_closed_fraction(log, w),
        "max_foot_slip_m": max_foot_slip(log),
    }


def recovery_time(t: np.ndarray, signal: np.ndarray, t_event: float, reference: float,
                  tolerance: float) -> float | None:
    """Time after ``t_event`` from which ``signal`` stays within ``tolerance`` of ``reference``.

    Returns ``None`` if it never settles by the end of the log, or if it never left the band
    then the recovery time is 0.
    """
    after = t >= t_event
    outside = after & (np.abs(signal - reference) > tolerance)
    if not outside.any():
        return 0.0
    last_outside = np.flatnonzero(outside)[-1]
    if last_outside == t.size - 1:
        return None
    return float(t[last_outside + 1] - t_event)


STRIKE_WINDOW_S = 0.3  # [s] after the first contact: the strike and the bob's follow-through


def bob_push_metrics(t: np.ndarray, push: np.ndarray, fell: bool) -> dict:
    """``strike_impulse_n_s`` and ``bob_lean_force_n`` (see :func:`impact_metrics`) from the
    ``bob_push`` channel; ``None`` where the bob never touched the robot."""
    impulse = push[1]
    touched = np.flatnonzero(np.abs(impulse) > 1e-6)
    if touched.size == 0:
        return {"strike_impulse_n_s": None, "bob_lean_force_n": None}
    k_contact = touched[0]
    k_end = min(np.searchsorted(t, t[k_contact] + STRIKE_WINDOW_S), t.size - 1)
    lean = None if fell else float(np.mean(np.abs(push[0][t >= t[-1] - 0.2])))
    return {"strike_impulse_n_s": float(abs(impulse[k_end])), "bob_lean_force_n": lean}


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    """The trapezoidal integral of ``y`` over ``t``: written out because numpy 1.26 (which
    pyproject allows) has no ``trapezoid`` and numpy 2 deprecates ``trapz``."""
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def impact_metrics(log: dict, t_impact: float, fell: bool) -> dict:
    """Experiment I's numbers for one estimator mode.

    ``max_alpha_est_error_deg`` is the largest |alpha_est| (the truth is the flat board, 0),
    ``max_foot_tilt_deg`` the largest true sole tilt relative to the board, and
    ``recovery_time_s`` the time after the impact from which the waist pitch stays within 1 deg
    of its value just before the impact (``None`` if never, if the robot fell, or if the log
    ends before the impact: ``reached_impact`` false), and
    ``final_waist_pitch_offset_deg`` the waist pitch over the log's last 0.2 s minus that value
    (``None`` if the robot fell or the log ends before the impact): where the robot settled.
    After the strike the bob hangs against the torso (it touches the standing robot 5 deg from
    its vertical) and the compliant robot yields to that lean, so the offset is not 0, and the
    1 deg band of ``recovery_time_s`` is measured from a posture the robot no longer returns to.
    ``settling_time_s`` is ``recovery_time_s`` with the band centred on that settled pitch
    instead (``None`` where the offset is): how long the sway takes to die out, whatever the
    bob's lean moved the posture to.  It is not the issue's recovery criterion, which keeps the
    posture before the impact, and where a slow lean grazes that band's edge ``recovery_time_s``
    jumps with the impact speed (``docs/studies.md``, ``impact_scan``); it is a band crossing
    too, and jumps where an overshoot grazes its own band (point contact, logic: 1.06 s at
    0.66 m/s, 1.76 s at 0.68, the overshoot 0.987 and 1.095 deg).  ``sway_iae_deg_s`` has no
    band: the integral of the absolute error |waist pitch - settled pitch| from the impact to
    the log's end [deg s] (trapezoidal; ``None`` where the offset is), which a swing grazing
    1 deg changes only by its own small area.  The run's last 0.2 s must be at rest for either
    to mean anything: a run that ends while still swaying reports its last swing.
    With the ``bob_push`` channel: ``strike_impulse_n_s``, the impulse the bob gave the robot
    (toward -x for a strike from the front, as a magnitude) within :data:`STRIKE_WINDOW_S` of
    the first contact, the follow-through included; and ``bob_lean_force_n``, the bob's mean
    force on the robot over the log's last 0.2 s (``None`` if the robot fell).
    """
    t = log["t"]
    pitch = log["pelvis_rpy"][1]
    before = (t >= t_impact - 0.2) & (t <= t_impact)
    if not before.any():  # the run ended (fell) before the impact: compare with the start
        before = t <= t[0]
    reference = float(np.mean(pitch[before]))
    reached = bool(t[-1] >= t_impact)
    rec = (recovery_time(t, pitch, t_impact, reference, math.radians(1.0))
           if reached and not fell else None)
    error = log["alpha_est"] - log["board_angles"]
    offset = settling = iae = None
    if not fell and t[-1] >= t_impact:
        settled = float(np.mean(pitch[t >= t[-1] - 0.2]))
        offset = float((settled - reference) * DEG)
        settling = recovery_time(t, pitch, t_impact, settled, math.radians(1.0))
        after = t >= t_impact
        iae = float(_trapezoid(np.abs(pitch[after] - settled), t[after]) * DEG)
    push = {}
    if "bob_push" in log:
        push = bob_push_metrics(t, log["bob_push"], fell)
    return {
        **push,
        "fell": bool(fell),
        "max_foot_tilt_deg": float(np.max(np.abs(log["foot_tilt"])) * DEG),
        "max_alpha_est_error_deg": float(np.max(np.abs(error)) * DEG),
        "recovery_time_s": rec,
        "final_waist_pitch_offset_deg": offset,
        "settling_time_s": settling,
        "sway_iae_deg_s": iae,
        "gate_closed_fraction_after_impact": (
            gate_closed_fraction(log, t >= t_impact) if reached else None),
        "reached_impact": reached,
    }

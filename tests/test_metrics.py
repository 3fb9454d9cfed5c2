"""Experiment I's recovery metrics and Experiment III's bottle metrics on synthetic logs whose
answers follow from their definitions (``slopebal_drake.metrics``): the recovery band is 1 deg
around the pitch before the impact, the settled offset is the last 0.2 s's mean minus that
pitch, and the bottle's maxima are the window's while ``bottle_upright`` is the whole run's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slopebal_drake import metrics as mt

T_IMPACT = 1.0


def _log(pitch_deg: np.ndarray, t: np.ndarray) -> dict:
    n = t.size
    pitch = np.radians(pitch_deg)
    return {"t": t, "pelvis_rpy": np.vstack([np.zeros(n), pitch, np.zeros(n)]),
            "foot_tilt": np.zeros((2, n)), "alpha_est": np.zeros((2, n)),
            "board_angles": np.zeros((2, n)), "gate": np.ones((1, n))}


def _step_response(offset_deg: float, tau_s: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Pitch -1.4 deg, then a 3 deg kick at the impact decaying to ``-1.4 + offset``."""
    t = np.arange(0.0, 6.0, 0.005)
    after = t > T_IMPACT + 1e-9  # the samples up to the impact are the reference's
    decay = np.exp(-(t - T_IMPACT) / tau_s)
    pitch = -1.4 + np.where(after, offset_deg * (1.0 - decay) - 3.0 * decay, 0.0)
    return t, pitch


def test_recovery_time_is_when_the_pitch_last_enters_the_1_deg_band():
    t, pitch = _step_response(0.0, tau_s=0.3)
    m = mt.impact_metrics(_log(pitch, t), T_IMPACT, fell=False)
    # 3 exp(-s / 0.3) = 1  =>  s = 0.3 ln 3, to the 5 ms sample after it
    assert m["recovery_time_s"] == pytest.approx(0.3 * math.log(3.0), abs=0.006)


def test_settled_offset_is_where_the_pitch_ends_relative_to_before_the_impact():
    t, pitch = _step_response(-0.9)
    m = mt.impact_metrics(_log(pitch, t), T_IMPACT, fell=False)
    assert m["final_waist_pitch_offset_deg"] == pytest.approx(-0.9, abs=1e-6)


def test_an_offset_near_the_band_edge_delays_the_recovery():
    """Settling 0.9 deg away, the deviation is -0.9 - 2.1 exp(-s / tau): it stays within 1 deg
    after tau ln(2.1 / 0.1), against tau ln 3 when the pitch settles where it started."""
    t, pitch = _step_response(-0.9, tau_s=0.3)
    m = mt.impact_metrics(_log(pitch, t), T_IMPACT, fell=False)
    assert m["recovery_time_s"] == pytest.approx(0.3 * math.log(2.1 / 0.1), abs=0.006)


def test_a_fall_has_no_recovery_and_no_settled_offset():
    t, pitch = _step_response(-0.9)
    m = mt.impact_metrics(_log(pitch, t), T_IMPACT, fell=True)
    assert m["recovery_time_s"] is None and m["final_waist_pitch_offset_deg"] is None


def test_a_log_that_ends_before_the_impact_has_no_recovery():
    t, pitch = _step_response(0.0)
    early = t < T_IMPACT - 0.5
    m = mt.impact_metrics(_log(pitch[early], t[early]), T_IMPACT, fell=False)
    assert m["reached_impact"] is False
    assert m["recovery_time_s"] is None and m["final_waist_pitch_offset_deg"] is None


def _surfboard_log(tilt_deg: np.ndarray, offset_m: np.ndarray, t: np.ndarray) -> dict:
    n = t.size
    return {"t": t, "bottle_tilt": np.radians(tilt_deg)[None, :],
            "bottle_offset": offset_m[None, :], "pelvis_rpy": np.zeros((3, n)),
            "alpha_filter": np.zeros((2, n)), "board_angles": np.zeros((2, n))}


def test_bottle_tilt_is_the_windows_and_upright_is_the_whole_runs():
    # A 3 deg rock at 0.3 s (before the window at 2.4 s), 2 deg at 5 s inside it, and a 4 cm
    # slide at 0.5 s: the window's maxima are 2 deg and 1 cm, the whole run's tilt 3 deg;
    # a 25 deg tilt before the window still makes the bottle not upright.
    t = np.arange(0.0, 8.0, 0.005)
    tilt = np.where(np.abs(t - 0.3) < 0.01, 3.0, np.where(np.abs(t - 5.0) < 0.01, 2.0, 0.5))
    offset = np.where(np.abs(t - 0.5) < 0.01, 0.04, 0.01)
    m = mt.surfboard_metrics(_surfboard_log(tilt, offset, t), 2.4)
    assert m["bottle_max_tilt_deg"] == pytest.approx(2.0)
    assert m["bottle_max_offset_m"] == pytest.approx(0.01)
    assert m["bottle_max_tilt_whole_run_deg"] == pytest.approx(3.0)
    assert m["bottle_upright"] is True
    tipped = np.where(np.abs(t - 0.3) < 0.01, 25.0, tilt)
    assert mt.surfboard_metrics(_surfboard_log(tipped, offset, t), 2.4)["bottle_upright"] is False


def test_max_foot_slip_is_the_largest_in_plane_displacement_of_either_foot():
    # Both feet start at their stance places on the board (x, y, z in the board frame). The
    # left one sinks 2 mm (z: not a slip) and slides (3, 4) mm at t = 1 s, then back by half;
    # the right one slides 1 mm along -y. The largest in-plane distance from the start: 5 mm.
    t = np.arange(0.0, 2.0, 0.005)
    feet = np.tile(np.array([0.0, 0.0726, 0.025, 0.0, -0.0726, 0.025])[:, None], (1, t.size))
    feet[2, t >= 0.5] -= 0.002
    feet[0, t >= 1.0] += 0.003
    feet[1, t >= 1.0] += 0.004
    feet[0:2, t >= 1.5] -= np.array([[0.0015], [0.002]])
    feet[4, t >= 0.2] -= 0.001
    assert mt.max_foot_slip({"t": t, "feet_board": feet}) == pytest.approx(0.005, rel=1e-9)
    assert mt.max_foot_slip({"t": t}) is None


def test_gate_closed_fraction_counts_the_windows_closed_samples_only():
    # 8 s at 5 ms; the window starts between two samples, at 2.4025 s (1119 samples). The gate
    # is closed for the first 0.5 s (before the window) and over [4.0, 4.5) s: 100 samples.
    t = np.arange(0.0, 8.0, 0.005)
    n = t.size
    gate = np.where((t < 0.5) | ((t >= 4.0 - 1e-9) & (t < 4.5 - 1e-9)), 0.0, 1.0)
    log = {"t": t, "p_cop": np.zeros((2, n)), "p_cop_true": np.zeros((2, n)),
           "pelvis_rpy": np.zeros((3, n)), "alpha_filter": np.zeros((2, n)),
           "alpha_filter_dot": np.zeros((2, n)), "board_angles": np.zeros((2, n)),
           "gate": gate[None, :]}
    assert mt.slope_metrics(log, 2.4025)["gate_closed_fraction"] == pytest.approx(100 / 1119)
    del log["gate"]
    assert mt.slope_metrics(log, 2.4025)["gate_closed_fraction"] is None


def test_settling_time_is_measured_from_where_the_pitch_settles():
    """Settling 0.9 deg away, the deviation from the settled pitch is -2.1 exp(-s / tau): within
    1 deg after tau ln 2.1, while the recovery band (around the pitch before the impact) waits
    for -0.9 - 2.1 exp(-s / tau) to pass -1, after tau ln 21."""
    t, pitch = _step_response(-0.9, tau_s=0.3)
    m = mt.impact_metrics(_log(pitch, t), T_IMPACT, fell=False)
    assert m["settling_time_s"] == pytest.approx(0.3 * math.log(2.1), abs=0.006)
    assert m["recovery_time_s"] == pytest.approx(0.3 * math.log(21.0), abs=0.006)


def test_a_fall_has_no_settling_time():
    t, pitch = _step_response(0.0)
    assert mt.impact_metrics(_log(pitch, t), T_IMPACT, fell=True)["settling_time_s"] is None


def test_sway_iae_is_the_area_between_the_pitch_and_where_it_settles():
    """Settling 0.9 deg away, |pitch - settled| = 2.1 exp(-s / tau) after the impact: its
    integral over the 5 s after it is 2.1 tau (1 - exp(-5 / tau)) deg s."""
    t, pitch = _step_response(-0.9, tau_s=0.3)
    m = mt.impact_metrics(_log(pitch, t), T_IMPACT, fell=False)
    expected = 2.1 * 0.3 * (1.0 - math.exp(-5.0 / 0.3))
    # The trapezoid between the reference sample at the impact and the kicked one after it,
    # and the 5 ms samples of the decay, are within 0.01 deg s of the integral.
    assert m["sway_iae_deg_s"] == pytest.approx(expected, abs=0.01)
    assert mt.impact_metrics(_log(pitch, t), T_IMPACT, fell=True)["sway_iae_deg_s"] is None


def test_a_swing_grazing_the_band_moves_the_settling_time_but_not_the_sway_iae():
    """A 2 deg kick decaying with tau = 0.2 s, then a late swing (a Gaussian of height h,
    sigma 0.1 s, 1.5 s after the impact): h = 0.98 deg stays inside the settling band, 1.02
    leaves it, so the settling time moves from the kick's tau ln 2 to past 1.5 s, while the
    sway's area grows by the swings' difference, 0.04 sigma sqrt(2 pi) deg s."""
    t = np.arange(0.0, 6.0, 0.001)
    s = t - T_IMPACT
    after = s > 1e-9
    sigma = 0.1

    def metrics_for(h):
        swing = h * np.exp(-0.5 * ((s - 1.5) / sigma) ** 2)
        pitch = -1.4 + np.where(after, -2.0 * np.exp(-s / 0.2) + swing, 0.0)
        return mt.impact_metrics(_log(pitch, t), T_IMPACT, fell=False)

    inside, outside = metrics_for(0.98), metrics_for(1.02)
    assert inside["settling_time_s"] == pytest.approx(0.2 * math.log(2.0), abs=0.002)
    assert outside["settling_time_s"] > 1.5
    assert outside["sway_iae_deg_s"] - inside["sway_iae_deg_s"] == pytest.approx(
        0.04 * sigma * math.sqrt(2.0 * math.pi), rel=0.01)

"""The full robot linearised on constant slopes, against the simulation.

The ``envelope_sag`` study found the spring-sag compensation costing the robot the 24 and
28 deg constant slopes it holds without it.  Linearised there (``tools/slope_sway.py``), the
sagittal sway (about 0.94 Hz) is barely damped without the compensation and grows with it;
the simulations agree on both.  Measured: -0.067 1/s linear against -0.067 1/s simulated
without, +0.550 1/s with (tau_c 1 s), the simulation falling at 13.3 s.
"""

import math

import numpy as np
import pytest

from slopebal_drake.analysis import full_robot as fr
from slopebal_drake.diagram import build_diagram
from slopebal_drake.run import simulate

SLOPE_DEG = 24.0
SAG_ON = (("controller.sag_compensation.enabled", 1),
          ("controller.sag_compensation.time_constant_s", 1.0))


def _sway(settings):
    setup = fr.ramped_slope_setup(SLOPE_DEG, settings)
    lin = fr.linearize_ramped_slope(setup)
    sway = fr.oscillatory_modes(lin.closed, count=1)[0]
    return setup, lin, sway


def _simulate(setup, duration):
    s = fr.analysis_scenario(setup)
    s.duration_s = duration
    return s, simulate(build_diagram(s), duration, progress=False)


@pytest.mark.slow
def test_on_a_steep_slope_the_sway_decays_at_the_linear_models_rate():
    setup, lin, sway = _sway(())
    still = fr.board_still_from(fr.analysis_scenario(setup))  # the ramp's end, 8.4 s
    assert lin.equilibrium.time > still  # settled after the ramp
    assert 0.8 < sway["frequency_hz"] < 1.1
    assert -0.2 < sway["rate_per_s"] < 0.0  # stable, barely damped
    s, r = _simulate(setup, still + 13.0)
    assert not r.fell
    t, pitch = r.logs["t"], r.logs["pelvis_rpy"][1]
    starts = still + np.array([1.0, 5.0, 9.0])
    std = [np.std(pitch[(t >= a) & (t < a + 4.0)]) for a in starts]
    simulated = np.polyfit(starts, np.log(std), 1)[0]
    assert simulated == pytest.approx(sway["rate_per_s"], rel=0.2)


@pytest.mark.slow
def test_on_a_steep_slope_the_sag_compensation_makes_the_sway_grow_and_the_robot_fall():
    setup, lin, sway = _sway(SAG_ON)
    assert 0.8 < sway["frequency_hz"] < 1.1
    assert sway["abs"] > 1.0 and sway["rate_per_s"] > 0.1
    assert lin.closed.max_abs_eig() == pytest.approx(sway["abs"])  # the sway is the worst
    s, r = _simulate(setup, 14.0)
    assert r.fell and r.fall_time_s > fr.board_still_from(s)  # after the ramp, not during


def test_oscillatory_modes_of_a_known_model():
    """Two damped pairs and a real pole: the pairs come out slowest first, with the rates and
    damping ratios of their continuous poles."""
    dt = 1e-3
    poles = [complex(-0.5, 2 * math.pi * 1.0), complex(-3.0, 2 * math.pi * 5.0), -0.01]
    blocks = []
    for p in poles:
        z = np.exp(p * dt)
        blocks.append(np.array([[z.real, -z.imag], [z.imag, z.real]]) if p.imag else
                      np.array([[z.real]]))
    n = sum(b.shape[0] for b in blocks)
    A = np.zeros((n, n))
    i = 0
    for b in blocks:
        A[i:i + b.shape[0], i:i + b.shape[0]] = b
        i += b.shape[0]
    model = fr.FullLinearModel(A=A, B=np.zeros((n, 0)), C=np.zeros((0, n)), D=np.zeros((0, 0)),
                               dt=dt, state_names=[f"x{k}" for k in range(n)], input_names=[],
                               output_names=[], removed=[], removed_coupling=0.0,
                               removed_coupling_by_name={}, open_loop=False, ik_residual=0.0,
                               h=1e-6, evaluations=0, wall_time_s=0.0)
    modes = fr.oscillatory_modes(model, min_hz=0.2, count=3)
    assert [round(m["frequency_hz"], 6) for m in modes] == [1.0, 5.0]
    assert modes[0]["rate_per_s"] == pytest.approx(-0.5, rel=1e-9)
    assert modes[1]["rate_per_s"] == pytest.approx(-3.0, rel=1e-9)
    assert modes[0]["damping_ratio"] == pytest.approx(0.5 / abs(poles[0]), rel=1e-9)


# ---- the delay margins on a slope ------------------------------------------------------------


@pytest.fixture(scope="module")
def slope18():
    setup = fr.ramped_slope_setup(18.0)
    return setup, fr.linearize_ramped_slope(setup)


def _margins(lin, axis):
    L = fr.axis_loop_transfer(lin.open.reduced(), axis)
    return fr.loop_margins(L, max_abs_eig=lin.closed.max_abs_eig()).margins


@pytest.mark.slow
def test_on_an_18_deg_slope_the_sagittal_delay_margin_is_a_fast_modes(slope18):
    """Level ground's sagittal delay margin (47 ms, a 53 rad/s crossover) is set by the slow
    loop; on an 18 deg slope, knees straighter, a crossover above 100 rad/s sets it below
    15 ms (measured: 10.9 ms at 157 rad/s), while the loop stays stable and the gain margin
    hardly moves (8.58 dB against 8.13)."""
    _setup, lin = slope18
    assert lin.closed.max_abs_eig() < 1.0
    m = _margins(lin, "sagittal")
    assert m.delay_margin_ms < 15.0
    assert m.delay_crossover_rad_s > 100.0
    assert 7.0 < m.gain_margin_db < 10.0


@pytest.mark.slow
def test_on_an_18_deg_slope_the_sagittal_delay_margin_holds_in_simulation(slope18):
    """The delay margin's edges on the slope, simulated with the delay on the sagittal torque
    alone: 3 periods short of the first unstable delay the swing decays, 3 past it it grows at
    the linear model's rate within 5 % (measured: first unstable 11 periods; -5.02 1/s against
    -4.68, +2.024 against +2.028 at 24 Hz)."""
    setup, lin = slope18
    chk = fr.delay_margin_check(lin, "sagittal", setup=setup)
    first = chk["first_unstable_delay_periods"]
    assert first == math.ceil(_margins(lin, "sagittal").delay_margin_ms)
    short, past = chk["cases"]
    assert short["simulated_rate_1_s"] < 0.0 < past["simulated_rate_1_s"]
    assert past["simulated_rate_1_s"] == pytest.approx(past["predicted_rate_1_s"], rel=0.05)


def _lateral_ripple_on_20_deg(ik_newton_tol: float) -> tuple[float, float]:
    """Peak [m] and frequency [Hz] of the lateral F/T COP's content above 50 Hz in 10-12 s of
    a run that ramps the board to 20 deg (4 deg/s from 1 s, still from 7.4 s)."""
    from pydrake.systems.analysis import Simulator

    from slopebal_drake.diagram import collect_logs

    s = fr.analysis_scenario(fr.ramped_slope_setup(20.0))
    s.controller.ik_newton_tol = ik_newton_tol
    loop = build_diagram(s, log_period=1e-3)
    simulator = Simulator(loop.diagram)
    simulator.AdvanceTo(12.0)
    logs = collect_logs(loop, simulator.get_context())
    y = logs["p_cop"][1][logs["t"] > 10.0]
    f = np.fft.rfftfreq(y.size, 1e-3)
    Y = np.where(f > 50.0, np.fft.rfft(y - y.mean()), 0.0)
    return float(np.abs(np.fft.irfft(Y, n=y.size)).max()), float(f[np.argmax(np.abs(Y))])


@pytest.mark.slow
def test_on_a_20_deg_slope_the_ik_tolerance_leaves_a_lateral_limit_cycle():
    """At 20 deg the lateral loop through the IK's rates has a 1.6 ms delay margin.  With the
    IK's Newton tolerance at its default (1e-6) that loop settles into a lateral COP ripple
    above 100 Hz (measured: 0.79 mm at 136 Hz), at 1e-10 it does not (below 1e-3 mm; measured
    none): a limit cycle whose size is the tolerance's, not noise."""
    peak, hz = _lateral_ripple_on_20_deg(1e-6)
    assert peak > 3e-4 and 100.0 < hz < 200.0
    peak_tight, _ = _lateral_ripple_on_20_deg(1e-10)
    assert peak_tight < 1e-6


# ---- the IK's velocity reference on a 20 deg slope ---------------------------------------------


def _lateral_delay_margin_on_20_deg(settings=()) -> float:
    lin = fr.linearize_ramped_slope(fr.ramped_slope_setup(20.0, settings))
    return _margins(lin, "lateral").delay_margin_ms


@pytest.mark.slow
def test_on_a_20_deg_slope_a_lowpassed_velocity_reference_restores_the_lateral_margin():
    """At 20 deg the lateral loop through the IK's rates has a delay margin under 2.5 ms
    (measured: 1.6 ms at 744 rad/s).  Its ``v_d``, the backward difference of ``q_d``, is a
    high-pass on the way to the joints' dampers: low-passed at 5 Hz
    (``controller.ik_velocity: lowpass``), the margin is above 10 ms (measured: 13.2 ms)."""
    assert _lateral_delay_margin_on_20_deg() < 2.5
    lowpass = (("controller.ik_velocity", "lowpass"),
               ("controller.ik_velocity_cutoff_hz", 5.0))
    assert _lateral_delay_margin_on_20_deg(lowpass) > 10.0

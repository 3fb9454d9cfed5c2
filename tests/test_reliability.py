"""Reliability (issue 8): runtime faults are survived or reported, and no result is lost.

Block level: every block holds its last valid outputs on a NaN / inf input and counts it.
Closed loop (short runs of ``flat_balance``, at most 0.6 simulated s each): sensor faults
injected between the sensors and the controller (NaN, inf, F/T dropout, spikes, a noise burst),
forced IK failures, a real fall, solver errors (a real NaN reaching the plant, and a simulator
that raises), atomic writes with metadata, and identical metrics for the same scenario and seed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator

from slopebal_drake import cli, experiments
from slopebal_drake import run as run_module
from slopebal_drake.diagram import CONTROLLER_CHANNELS, build_diagram
from slopebal_drake.faults import FAULT_BLOCKS, FAULT_CHANNELS, fault_metrics
from slopebal_drake.robot.model import make_controller_plant, nominal_posture_vector
from slopebal_drake.run import simulate
from slopebal_drake.scenario import FaultScenario, Scenario, load_scenario, validate
from slopebal_drake.sensors.faults import SIGNALS, FaultInjection, SensorFaultInjector
from slopebal_drake.systems import (
    AdmittanceParams,
    AttitudeCompensator,
    DiscreteAdmittance,
    EstimatorParams,
    FilterParams,
    FootForceTorqueResultant,
    InclinationFilter,
    LogicTerrainEstimator,
)

NAN, INF = math.nan, math.inf
STAND = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 150.0])  # a standing foot's wrench [N m; N]
CHANNELS_THAT_MUST_STAY_FINITE = ("tau", "f_z", "p_cop", "alpha_est", "alpha_foot",
                                  "alpha_filter", "alpha_filter_dot", "q0", "R_body", "theta_d",
                                  "p_BCom_d")


# ---------------------------------------------------------------------------------------------
# Blocks: hold the last valid outputs, raise the flag, count the ticks.
# ---------------------------------------------------------------------------------------------
def _tick(system, context, t):
    """Advance a block with fixed inputs to time t (its periodic events run)."""
    simulator = Simulator(system, context)
    simulator.AdvanceTo(t)


def _step(system, context):
    """One periodic discrete update of every group, written back."""
    xd = system.EvalUniquePeriodicDiscreteUpdate(context)
    for g in range(xd.num_groups()):
        context.SetDiscreteState(g, xd.get_vector(g).CopyToVector())


@pytest.mark.parametrize("bad", [NAN, INF, -INF])
@pytest.mark.parametrize("side", [0, 1])
def test_resultant_holds_last_valid_outputs(bad, side):
    s = FootForceTorqueResultant()
    c = s.CreateDefaultContext()
    wl = STAND + [1.0, -2.0, 0, 0, 0, 0]
    s.get_input_port(0).FixValue(c, wl)
    s.get_input_port(1).FixValue(c, STAND)
    _tick(s, c, 0.0025)  # three monitor ticks with valid inputs
    valid = [s.get_output_port(i).Eval(c).copy() for i in range(3)]
    assert s.GetOutputPort("fault").Eval(c)[0] == 0.0
    broken = (wl if side == 0 else STAND).copy()
    broken[side * 2 + 3] = bad
    s.get_input_port(side).FixValue(c, broken)
    for i in range(3):
        np.testing.assert_array_equal(s.get_output_port(i).Eval(c), valid[i])
    assert s.GetOutputPort("fault").Eval(c)[0] == 1.0
    _tick(s, c, 0.0055)  # ticks at 3, 4, 5 ms see the bad input
    assert s.GetOutputPort("fault_count").Eval(c)[0] == 3.0
    for i in range(3):
        np.testing.assert_array_equal(s.get_output_port(i).Eval(c), valid[i])
    s.get_input_port(side).FixValue(c, STAND)  # recovers at once (feedthrough)
    assert s.GetOutputPort("fault").Eval(c)[0] == 0.0
    np.testing.assert_allclose(s.get_output_port(1).Eval(c), [300.0])
    assert s.num_discrete_state_groups() == 0  # still a pure feedthrough block


def test_resultant_before_any_valid_input_reads_zero():
    s = FootForceTorqueResultant()
    c = s.CreateDefaultContext()
    s.get_input_port(0).FixValue(c, np.full(6, NAN))
    s.get_input_port(1).FixValue(c, STAND)
    for i in range(3):
        np.testing.assert_array_equal(s.get_output_port(i).Eval(c), 0.0)


def test_compensator_holds_each_output_on_its_own_input():
    s = AttitudeCompensator()
    c = s.CreateDefaultContext()
    s.get_input_port(0).FixValue(c, [0.05, -0.1])
    s.get_input_port(1).FixValue(c, [0.2, 0.3])
    _tick(s, c, 0.0015)
    q0, q0_dot, R = (s.get_output_port(i).Eval(c).copy() for i in range(3))
    s.get_input_port(1).FixValue(c, [NAN, 0.0])  # only the rate is bad
    np.testing.assert_array_equal(s.get_output_port(1).Eval(c), q0_dot)
    assert s.GetOutputPort("fault").Eval(c)[0] == 1.0
    s.get_input_port(0).FixValue(c, [0.07, -0.1])  # q0 and R_body still follow alpha
    np.testing.assert_array_equal(s.get_output_port(0).Eval(c), [-0.07, 0.1])
    s.get_input_port(0).FixValue(c, [INF, 0.0])
    np.testing.assert_array_equal(s.get_output_port(0).Eval(c), q0)
    np.testing.assert_array_equal(s.get_output_port(2).Eval(c), R)
    _tick(s, c, 0.0035)
    assert s.GetOutputPort("fault_count").Eval(c)[0] == 2.0


@pytest.fixture(scope="module")
def kin_plant():
    return make_controller_plant()[0]


@pytest.mark.parametrize("port, value", [
    ("imu_orientation", [NAN, 0.0, 0.0, 0.0]),
    ("imu_orientation", [INF, 0.0, 0.0, 0.0]),
    ("imu_orientation", [0.0, 0.0, 0.0, 0.0]),  # zero norm: invalid too
    ("q", "nan_q"),
    ("p_cop", [NAN, 0.0]),
])
def test_estimator_holds_alpha_on_invalid_input(kin_plant, port, value):
    s = LogicTerrainEstimator(kin_plant, EstimatorParams(mode="always_update",
                                                         fault_monitor=True))
    c = s.CreateDefaultContext()
    s.set_initial_state(c, alpha_est=[0.1, 0.2], alpha_foot=[0.1, 0.2])
    q = nominal_posture_vector()
    inputs = {"imu_orientation": [1.0, 0.0, 0.0, 0.0], "q": q, "p_cop": [0.0, 0.0]}
    if value == "nan_q":
        value = q.copy()
        value[4] = NAN
    inputs[port] = value
    for name, v in inputs.items():
        s.GetInputPort(name).FixValue(c, v)
    for _ in range(3):
        _step(s, c)
    np.testing.assert_array_equal(s.GetOutputPort("alpha_est").Eval(c), [0.1, 0.2])
    np.testing.assert_array_equal(s.GetOutputPort("alpha_foot").Eval(c), [0.1, 0.2])
    assert s.GetOutputPort("gate").Eval(c)[0] == 0.0
    assert s.GetOutputPort("fault").Eval(c)[0] == 1.0
    assert s.GetOutputPort("fault_count").Eval(c)[0] == 3.0
    s.GetInputPort(port).FixValue(c, {"imu_orientation": [1.0, 0, 0, 0], "q": q,
                                      "p_cop": [0.0, 0.0]}[port])
    _step(s, c)
    assert s.GetOutputPort("fault").Eval(c)[0] == 0.0
    assert s.GetOutputPort("fault_count").Eval(c)[0] == 3.0
    assert np.all(np.abs(s.GetOutputPort("alpha_est").Eval(c)) < 0.05)  # updates again


def test_estimator_without_monitor_still_holds(kin_plant):
    s = LogicTerrainEstimator(kin_plant, EstimatorParams(mode="always_update"))
    assert not s.HasOutputPort("fault") and s.num_discrete_state_groups() == 1
    c = s.CreateDefaultContext()
    s.set_initial_state(c, alpha_est=[0.1, 0.2])
    q = nominal_posture_vector().copy()
    q[0] = NAN
    s.GetInputPort("imu_orientation").FixValue(c, [1.0, 0, 0, 0])
    s.GetInputPort("q").FixValue(c, q)
    s.GetInputPort("p_cop").FixValue(c, [0.0, 0.0])
    _step(s, c)
    np.testing.assert_array_equal(s.GetOutputPort("alpha_est").Eval(c), [0.1, 0.2])


@pytest.mark.parametrize("monitor", [False, True])
def test_filter_holds_both_outputs(monitor):
    s = InclinationFilter(FilterParams(fault_monitor=monitor))
    c = s.CreateDefaultContext()
    u = s.get_input_port(0)
    u.FixValue(c, [0.1, -0.2])
    for _ in range(5):
        _step(s, c)
    y, y_dot = (s.get_output_port(i).Eval(c).copy() for i in range(2))
    u.FixValue(c, [0.1, NAN])
    for _ in range(4):
        _step(s, c)
    np.testing.assert_array_equal(s.get_output_port(0).Eval(c), y)
    np.testing.assert_array_equal(s.get_output_port(1).Eval(c), y_dot)
    if monitor:
        assert s.GetOutputPort("fault").Eval(c)[0] == 1.0
        assert s.GetOutputPort("fault_count").Eval(c)[0] == 4.0
    else:
        assert not s.HasOutputPort("fault")
    u.FixValue(c, [0.1, -0.2])
    _step(s, c)  # continues from the held state, as if the bad samples never came
    a = s.params.pole
    np.testing.assert_allclose(s.get_output_port(0).Eval(c), a * y + (1 - a) * np.array(
        [0.1, -0.2]), rtol=1e-14)


@pytest.mark.parametrize("monitor", [False, True])
@pytest.mark.parametrize("port", ["tau", "q0", "q0_dot", "alpha"])
def test_admittance_holds_its_state(monitor, port):
    s = DiscreteAdmittance(AdmittanceParams(fault_monitor=monitor))
    c = s.CreateDefaultContext()
    for name, v in (("tau", [1.0, -2.0]), ("q0", [0.01, 0.02]), ("q0_dot", [0.0, 0.1]),
                    ("alpha", [0.02, -0.01])):
        s.GetInputPort(name).FixValue(c, v)
    for _ in range(3):
        _step(s, c)
    x = c.get_discrete_state(0).CopyToVector()
    s.GetInputPort(port).FixValue(c, [INF, NAN])
    for _ in range(2):
        _step(s, c)
    np.testing.assert_array_equal(c.get_discrete_state(0).CopyToVector(), x)
    assert np.all(np.isfinite(s.get_output_port(1).Eval(c)))
    if monitor:
        assert s.GetOutputPort("fault").Eval(c)[0] == 1.0
        assert s.GetOutputPort("fault_count").Eval(c)[0] == 2.0


def test_default_blocks_keep_the_papers_structure():
    """Without the monitor the stateful blocks are difference-equation systems (Linearize and
    the reduced model need that); the monitored ones add one group; all convert to AutoDiffXd
    and report the same faults."""
    for make in (lambda m: InclinationFilter(FilterParams(fault_monitor=m)),
                 lambda m: DiscreteAdmittance(AdmittanceParams(fault_monitor=m))):
        plain, monitored = make(False), make(True)
        assert plain.IsDifferenceEquationSystem()[0]
        assert monitored.num_discrete_state_groups() == 2
        ad = monitored.ToAutoDiffXd()
        assert monitored.ToSymbolicMaybe() is not None
        for system in (monitored, ad):
            c = system.CreateDefaultContext()
            for i in range(system.num_input_ports()):
                system.get_input_port(i).FixValue(c, np.array([NAN, 0.0]))
            _step(system, c)
            count = system.GetOutputPort("fault_count").Eval(c)[0]
            assert (count if system is monitored else count.value()) == 1.0
    for system in (FootForceTorqueResultant(), AttitudeCompensator()):
        assert system.ToAutoDiffXd().HasOutputPort("fault")


def _random_block_input(rng, name, size):
    """A plausible value for a block's input port (unit quaternion, posture near nominal, a
    standing foot's wrench, small angles and torques)."""
    if name == "imu_orientation":
        return RotationMatrix(RollPitchYaw(rng.uniform(-0.3, 0.3, 3))).ToQuaternion().wxyz()
    if name == "q":
        return nominal_posture_vector() + rng.normal(0.0, 0.05, size)
    if name.startswith("wrench"):
        return STAND + np.concatenate([rng.normal(0.0, 3.0, 5), rng.normal(0.0, 20.0, 1)])
    if name == "p_cop":
        return rng.uniform(-0.12, 0.15, size)  # inside and outside the firm region
    if name == "tau":
        return rng.normal(0.0, 5.0, size)
    return rng.normal(0.0, 0.05, size)  # angles [rad], rates [rad/s]


BLOCKS_WITH_FAULTS = {
    "resultant": lambda plant: FootForceTorqueResultant(),
    "estimator_logic": lambda plant: LogicTerrainEstimator(
        plant, EstimatorParams(fault_monitor=True)),
    "estimator_always_update": lambda plant: LogicTerrainEstimator(
        plant, EstimatorParams(mode="always_update", fault_monitor=True)),
    "estimator_none": lambda plant: LogicTerrainEstimator(
        plant, EstimatorParams(mode="none", alpha_est_init=(0.01, -0.02), fault_monitor=True)),
    "filter": lambda plant: InclinationFilter(FilterParams(fault_monitor=True)),
    "compensator": lambda plant: AttitudeCompensator(),
    "admittance": lambda plant: DiscreteAdmittance(AdmittanceParams(fault_monitor=True)),
}


@pytest.mark.parametrize("name", list(BLOCKS_WITH_FAULTS))
def test_autodiff_copy_holds_and_counts_faults_as_the_float_block(kin_plant, name):
    """The AutoDiffXd copy of each monitored block (what Drake's Linearize and the reduced
    model's analysis convert to) follows its float original tick by tick through a seeded
    sequence with non-finite samples on random ports: the same outputs (to 1e-12), every
    output finite, and a fault count equal to the number of ticks this test corrupted."""
    from pydrake.autodiffutils import AutoDiffXd, ExtractValue
    from pydrake.systems.analysis import Simulator_

    rng = np.random.default_rng(sum(map(ord, name)))  # seeded, one sequence per block
    system = BLOCKS_WITH_FAULTS[name](kin_plant)
    ad = system.ToAutoDiffXd()
    c, c_ad = system.CreateDefaultContext(), ad.CreateDefaultContext()
    sim, sim_ad = Simulator(system, c), Simulator_[AutoDiffXd](ad, c_ad)
    T = 1e-3  # every block's period
    ports = [system.get_input_port(i) for i in range(system.num_input_ports())]
    corrupted = 0
    for k in range(80):
        values = [_random_block_input(rng, p.get_name(), p.size()) for p in ports]
        if k > 2 and rng.random() < 0.25:  # a bad sample on one port, one element
            i = rng.integers(len(ports))
            values[i] = np.array(values[i], dtype=float)
            values[i][rng.integers(ports[i].size())] = rng.choice([NAN, INF, -INF])
            corrupted += 1
        for i, v in enumerate(values):
            system.get_input_port(i).FixValue(c, v)
            ad.get_input_port(i).FixValue(c_ad, v)
        sim.AdvanceTo((k + 0.5) * T)  # the tick at k T reads these inputs
        sim_ad.AdvanceTo((k + 0.5) * T)
        for j in range(system.num_output_ports()):
            out = system.get_output_port(j).Eval(c)
            out_ad = ExtractValue(ad.get_output_port(j).Eval(c_ad)).reshape(-1)
            port = system.get_output_port(j).get_name()
            assert np.all(np.isfinite(out)), (k, port, out)
            np.testing.assert_allclose(out_ad, out, rtol=1e-12, atol=1e-12, err_msg=f"{k} {port}")
    assert 10 <= corrupted < 40  # the sequence did exercise the holds
    assert system.GetOutputPort("fault_count").Eval(c)[0] == corrupted
    assert ExtractValue(ad.GetOutputPort("fault_count").Eval(c_ad))[0, 0] == corrupted


def test_ik_holds_on_non_finite_reference():
    from slopebal_drake.systems.com_inverse_kinematics import ComInverseKinematics

    ik = ComInverseKinematics()
    c = ik.CreateDefaultContext()
    ik.get_p_BCom_d_input_port().FixValue(c, [NAN, 0.0, 0.5])
    ik.get_R_body_input_port().FixValue(c, [1.0, 0.0, 0.0, 0.0])
    before = ik.get_q_d_output_port().Eval(c).copy()
    _step(ik, c)
    ik.get_p_BCom_d_input_port().FixValue(c, ik.p_BCom_nominal)
    ik.get_R_body_input_port().FixValue(c, [INF, 0.0, 0.0, 0.0])
    _step(ik, c)
    np.testing.assert_array_equal(ik.get_q_d_output_port().Eval(c), before)
    assert ik.get_ik_failures_output_port().Eval(c)[0] == 2.0


# ---------------------------------------------------------------------------------------------
# The fault injector.
# ---------------------------------------------------------------------------------------------
def test_injector_kinds_and_window():
    ramp = np.arange(6.0) + 1.0
    faults = [
        FaultInjection("wrench_left", "dropout", start=0.010, duration=0.010),
        FaultInjection("wrench_right", "spike", start=0.005, magnitude=500.0, components=(5,)),
        FaultInjection("imu_orientation", "nan", start=0.002, components=(0,)),
        FaultInjection("q", "inf", start=0.003, duration=0.002, components=(3, 4)),
    ]
    inj = SensorFaultInjector(faults)
    c = inj.CreateDefaultContext()
    values = {"wrench_left": ramp, "wrench_right": ramp, "imu_orientation": [1.0, 0, 0, 0],
              "q": np.zeros(SIGNALS["q"])}
    for name, v in values.items():
        inj.GetInputPort(name).FixValue(c, v)

    def out(name, t):
        c.SetTime(t)
        return inj.GetOutputPort(name).Eval(c)

    np.testing.assert_array_equal(out("wrench_left", 0.009), ramp)
    np.testing.assert_array_equal(out("wrench_left", 0.010), 0.0)  # window start included
    np.testing.assert_array_equal(out("wrench_left", 0.019), 0.0)
    np.testing.assert_array_equal(out("wrench_left", 0.020), ramp)  # end excluded: 10 samples
    np.testing.assert_array_equal(out("wrench_right", 0.005), ramp + [0, 0, 0, 0, 0, 500.0])
    np.testing.assert_array_equal(out("wrench_right", 0.006), ramp)  # one 1 ms sample
    assert np.isnan(out("imu_orientation", 0.002)[0]) and out("imu_orientation", 0.002)[1] == 0
    q = out("q", 0.004)
    assert np.isinf(q[3]) and np.isinf(q[4]) and q[5] == 0.0
    c.SetTime(0.010)
    assert inj.GetOutputPort("active").Eval(c)[0] == 1.0


def test_injector_noise_burst_is_seeded():
    def burst(seed):
        inj = SensorFaultInjector([FaultInjection("wrench_left", "noise", start=0.0,
                                                  duration=0.01, magnitude=5.0, seed=seed)])
        c = inj.CreateDefaultContext()
        inj.GetInputPort("wrench_left").FixValue(c, STAND)
        samples = []
        for k in range(12):
            c.SetTime(k * 1e-3)
            samples.append(inj.GetOutputPort("wrench_left").Eval(c).copy())
        return np.array(samples)

    a, b = burst(3), burst(3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, burst(4))
    np.testing.assert_array_equal(a[10:], np.tile(STAND, (2, 1)))  # after the window
    # 10 draws x 6 components of N(0, 5^2): the sample std is 5 within 4 standard errors
    # (5 / sqrt(2 n), n = 60); a variance of 5 (std 2.24) or a std of 10 would be far outside
    assert abs(np.std(a[:10] - STAND) - 5.0) < 4 * 5.0 / math.sqrt(2 * 60)


@pytest.mark.parametrize("kwargs", [
    dict(signal="foot", kind="nan", start=0.0), dict(signal="q", kind="melt", start=0.0),
    dict(signal="q", kind="nan", start=-1.0), dict(signal="q", kind="nan", start=0, duration=0),
    dict(signal="q", kind="nan", start=0.0, components=(23,)),
    dict(signal="q", kind="spike", start=0.0, magnitude=NAN),
    dict(signal="q", kind="nan", start=0.0, components=(1.7,)),  # was truncated to joint 1
    dict(signal="q", kind="nan", start=0.0, components=(True,)),
])
def test_injection_rejects_bad_options(kwargs):
    with pytest.raises(ValueError, match="FaultInjection"):
        FaultInjection(**kwargs)


def test_scenario_fault_signals_match_the_injector():
    from slopebal_drake import scenario
    from slopebal_drake.controller import DEFLECTION_INPUT, SENSOR_INPUTS
    from slopebal_drake.sensors.faults import ALWAYS_READ, FAULT_KINDS

    assert scenario.FAULT_SIGNALS == SIGNALS
    assert scenario.FAULT_KINDS == FAULT_KINDS
    # the injector passes what the controller reads: its sensor inputs, and the deflection
    assert ALWAYS_READ == SENSOR_INPUTS and set(SIGNALS) == {*SENSOR_INPUTS, DEFLECTION_INPUT}


# ---------------------------------------------------------------------------------------------
# Closed loop: short runs of flat_balance with injected faults.
# ---------------------------------------------------------------------------------------------
FAULT_AT = 0.2  # [s]
_RUNS: dict = {}


def _scenario(duration, faults=(), **changes) -> Scenario:
    s = load_scenario("flat_balance")
    s.duration_s = duration
    s.faults = list(faults)
    for key, value in changes.items():
        setattr(s, key, value)
    return s


def _run(key, duration, faults=(), sag=False):
    if key not in _RUNS:
        s = _scenario(duration, faults)
        s.controller.sag_compensation.enabled = sag
        loop = build_diagram(s)
        _RUNS[key] = (loop, simulate(loop, duration, progress=False))
    return _RUNS[key]


@pytest.fixture(scope="module")
def baseline():
    return _run("baseline", 0.6)


def _deviation(result, baseline_result):
    """Largest difference from the fault-free run: COM in B [m] and pelvis tilt [rad]."""
    n = result.logs["t"].size
    b = baseline_result.logs
    d_com = np.abs(result.logs["com_B"] - b["com_B"][:, :n]).max()
    d_tilt = np.abs(result.logs["pelvis_rpy"][:2] - b["pelvis_rpy"][:2, :n]).max()
    return float(d_com), float(d_tilt)


def _assert_finite_and_standing(result):
    assert result.error is None and not result.fell
    for channel in CHANNELS_THAT_MUST_STAY_FINITE:
        assert np.all(np.isfinite(result.logs[channel])), channel


def test_fault_channels_are_logged_and_no_injector_without_faults(baseline):
    loop, result = baseline
    assert set(FAULT_CHANNELS) <= set(CONTROLLER_CHANNELS)
    assert set(CONTROLLER_CHANNELS) - {"sag_fault_count"} <= set(result.logs)
    assert "sag_fault_count" not in result.logs  # no spring-sag compensation, no channel
    with pytest.raises(RuntimeError):
        loop.diagram.GetSubsystemByName("fault_injector")
    record = fault_metrics(result.logs)
    assert record["first_fault_time_s"] is None
    assert {b: r["ticks"] for b, r in record["faults"].items()} == dict.fromkeys(
        [*FAULT_BLOCKS, "ik"], 0)


def test_non_finite_sensor_values_are_held_and_recorded(baseline):
    """NaN on the left F/T (1 ms), inf on the right F/T (3 ms), NaN on the IMU (1 ms) and on
    one encoder (5 ms): the run goes on, nothing non-finite gets past the first block, and the
    record says which block held its outputs, how often and when."""
    faults = [
        FaultScenario("wrench_left", "nan", 0.200, 0.001),
        FaultScenario("wrench_right", "inf", 0.250, 0.003, components=[5]),
        FaultScenario("imu_orientation", "nan", 0.300, 0.001),
        FaultScenario("q", "nan", 0.350, 0.005, components=[3]),
    ]
    loop, result = _run("non_finite", 0.6, faults)
    _assert_finite_and_standing(result)
    record = fault_metrics(result.logs)["faults"]
    assert record["resultant"]["ticks"] == 4
    assert 0.200 <= record["resultant"]["first_time_s"] <= 0.200 + 0.006
    assert record["estimator"]["ticks"] == 6
    assert 0.300 <= record["estimator"]["first_time_s"] <= 0.300 + 0.006
    for block in ("filter", "compensator", "admittance", "ik"):
        assert record[block]["ticks"] == 0, block  # the first blocks held: none got through
    d_com, d_tilt = _deviation(result, baseline[1])
    assert d_com < 1e-3 and d_tilt < math.radians(0.2), (d_com, d_tilt)


def test_non_finite_deflection_is_held_by_the_sag_block_and_recorded():
    """With the spring-sag compensation on, NaN on every spring deflection for 5 ms: only the
    sag block sees it (5 held ticks, the first logged within a log period of the fault), the
    robot stands, and it moves less than 1 mm from the same run without the fault."""
    fault = FaultScenario("deflection", "nan", 0.300, 0.005)
    loop, result = _run("deflection_nan", 0.6, [fault], sag=True)
    _, clean = _run("sag_baseline", 0.6, sag=True)
    _assert_finite_and_standing(result)
    record = fault_metrics(result.logs)["faults"]
    assert record["sag"]["ticks"] == 5
    assert 0.300 <= record["sag"]["first_time_s"] <= 0.300 + 0.006
    for block in (*FAULT_BLOCKS, "ik"):
        assert record[block]["ticks"] == 0, block
    assert fault_metrics(clean.logs)["faults"]["sag"]["ticks"] == 0
    d_com, d_tilt = _deviation(result, clean)
    assert d_com < 1e-3 and d_tilt < math.radians(0.2), (d_com, d_tilt)


def test_a_deflection_fault_needs_the_sag_compensation():
    """A fault on ``deflection`` while nothing reads it is refused, in one line naming both."""
    s = _scenario(0.6, [FaultScenario("deflection", "nan", 0.3, 0.005)])
    with pytest.raises(ValueError, match=r"faults\[0\]\.signal .*sag_compensation\.enabled"):
        validate(s)
    with pytest.raises(ValueError, match="not read by this controller"):
        SensorFaultInjector([FaultInjection("deflection", "nan", 0.3)])


LONG_NAN = [FaultScenario("wrench_left", "nan", FAULT_AT, 0.1),
            FaultScenario("wrench_right", "nan", FAULT_AT, 0.1)]
SURVIVED = {
    # name: (faults, largest allowed COM deviation from the fault-free run [m])
    "ft_dropout_both_10ms": ([FaultScenario("wrench_left", "dropout", FAULT_AT, 0.01),
                              FaultScenario("wrench_right", "dropout", FAULT_AT, 0.01)], 3e-3),
    "ft_dropout_left_10ms": ([FaultScenario("wrench_left", "dropout", FAULT_AT, 0.01)], 3e-3),
    "ft_spike_fz_500N_1ms": ([FaultScenario("wrench_left", "spike", FAULT_AT, 0.001, 500.0,
                                            [5])], 3e-3),
    "ft_spike_tau_y_50Nm_1ms": ([FaultScenario("wrench_right", "spike", FAULT_AT, 0.001, 50.0,
                                               [1])], 3e-3),
    "ft_noise_burst_20N_50ms": ([FaultScenario("wrench_left", "noise", FAULT_AT, 0.05, 20.0,
                                               [3, 4, 5], seed=1)], 3e-3),
    "ft_nan_both_100ms": (LONG_NAN, 3e-3),
}


@pytest.mark.parametrize("name", list(SURVIVED))
def test_ft_dropout_and_spikes_are_survived(baseline, name):
    faults, tolerance = SURVIVED[name]
    _, result = _run(name, 0.4, faults)
    _assert_finite_and_standing(result)
    d_com, d_tilt = _deviation(result, baseline[1])
    assert d_com < tolerance and d_tilt < math.radians(1.0), (name, d_com, d_tilt)
    held = fault_metrics(result.logs)["faults"]["resultant"]["ticks"]
    assert held == (100 if name == "ft_nan_both_100ms" else 0)  # finite faults hold nothing


def test_ik_non_convergence_is_held_counted_and_in_the_metrics(monkeypatch, tmp_path):
    """20 forced IK failures (0.15 to 0.17 s): the last good solution is held, the robot
    stands, and metrics.json counts them."""
    from slopebal_drake.systems import com_inverse_kinematics as cik

    window = {"on": False}
    real_update, real_solve = cik.ComInverseKinematics._update, cik.ComIkProgram.solve

    def update(self, context, discrete_state):
        window["on"] = 0.15 - 1e-9 <= context.get_time() < 0.17 - 1e-9
        try:
            return real_update(self, context, discrete_state)
        finally:
            window["on"] = False

    def solve(self, *args, **kwargs):
        result = real_solve(self, *args, **kwargs)
        return dataclasses.replace(result, success=False) if window["on"] else result

    monkeypatch.setattr(cik.ComInverseKinematics, "_update", update)
    monkeypatch.setattr(cik.ComIkProgram, "solve", solve)
    data = experiments.run_scenario(_scenario(0.3), tmp_path, progress=False, plots=False)
    assert data["ik_failures"] == 20 and not data["fell"] and not data["errors"]
    logs = dict(np.load(tmp_path / "logs_logic.npz"))
    ik = fault_metrics(logs)["faults"]["ik"]
    assert ik["ticks"] == 20 and 0.15 <= ik["first_time_s"] <= 0.16


def test_metrics_json_records_where_and_when_faults_happened(tmp_path):
    s = _scenario(0.3, [FaultScenario("wrench_left", "nan", 0.1, 0.002)])
    data = experiments.run_scenario(s, tmp_path, progress=False, plots=False)
    assert data["faults"]["resultant"]["ticks"] == 2
    assert 0.1 <= data["first_fault_time_s"] <= 0.106


@pytest.mark.filterwarnings("ignore::slopebal_drake.diagram.AdmittanceStabilityWarning")
def test_fall_stops_early_and_everything_until_then_is_saved(tmp_path):
    """The default scenario (the paper's printed gains with eq. 12, unstable) falls in about
    1.5 s: the run stops at the next check, records fell and fall_time_s, and saves the logs."""
    s = Scenario(name="falls", duration_s=3.0)
    data = experiments.run_scenario(s, tmp_path, progress=False, plots=False)
    assert data["fell"] is True
    assert 0.2 < data["fall_time_s"] < 2.0
    simulated = data["simulated_s"]["logic"]
    assert data["fall_time_s"] <= simulated < s.duration_s - 0.3  # stopped early
    logs = np.load(tmp_path / "logs_logic.npz")
    assert logs["t"][-1] >= data["fall_time_s"] and logs["t"][-1] == pytest.approx(
        simulated, abs=0.006)
    assert run_module.fall_mask(dict(logs)).any()
    assert json.loads((tmp_path / "metrics.json").read_text())["fell"] is True


def test_nan_reaching_the_plant_is_caught_recorded_and_logs_kept(monkeypatch):
    """A real solver-side error: a NaN in the desired state from t = 0.1 s."""
    from slopebal_drake.systems import com_inverse_kinematics as cik

    real = cik.ComInverseKinematics._calc_desired_state

    def broken(self, context, output):
        real(self, context, output)
        if context.get_time() >= 0.1:
            v = output.get_value().copy()
            v[0] = NAN
            output.SetFromVector(v)

    monkeypatch.setattr(cik.ComInverseKinematics, "_calc_desired_state", broken)
    s = _scenario(0.3)
    result = simulate(build_diagram(s), s.duration_s, progress=False)
    assert result.error is not None and "NaN" in result.error and "\n" not in result.error
    assert result.sim_time_s == pytest.approx(0.1, abs=1e-6)
    assert result.logs["t"][-1] == pytest.approx(0.1, abs=0.006)
    assert np.all(np.isfinite(result.logs["com_B"]))


SAP_MESSAGE = ("MultibodyPlant's discrete update failed: SapSolver: the Hessian of the "
               "momentum cost is NaN")


class _FailingSimulator:
    """A Simulator that raises the SAP NaN error once it passes FAIL_AT."""

    FAIL_AT = 0.15

    def __init__(self, system, *args):
        self._simulator = Simulator(system, *args)

    def __getattr__(self, name):
        return getattr(self._simulator, name)

    def AdvanceTo(self, t):  # noqa: N802 (Drake's name)
        if t > self.FAIL_AT + 1e-9:
            now = self._simulator.get_context().get_time()
            self._simulator.AdvanceTo(max(self.FAIL_AT, now))
            raise RuntimeError(SAP_MESSAGE)
        return self._simulator.AdvanceTo(t)


@pytest.fixture
def failing_simulator(monkeypatch):
    monkeypatch.setattr(run_module, "Simulator", _FailingSimulator)


def test_solver_error_is_recorded_and_logs_saved(failing_simulator, tmp_path):
    data = experiments.run_scenario(_scenario(0.3), tmp_path, progress=False, plots=False)
    assert data["errors"] == {"logic": SAP_MESSAGE}
    assert data["simulated_s"]["logic"] == pytest.approx(0.15)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["errors"] == {"logic": SAP_MESSAGE}
    logs = np.load(tmp_path / "logs_logic.npz")
    assert logs["t"][-1] == pytest.approx(0.15, abs=0.006) and logs["t"].size >= 30


def test_solver_error_exit_status_is_non_zero(failing_simulator, tmp_path, capsys):
    out = tmp_path / "out"
    status = cli.main(["run", "flat_balance", "--out", str(out), "--duration", "0.3",
                       "--quiet"])
    captured = capsys.readouterr()
    assert status != 0 and status != cli.EXIT_USAGE
    assert "Traceback" not in captured.err + captured.out
    assert json.loads((out / "metrics.json").read_text())["errors"]["logic"] == SAP_MESSAGE
    assert (out / "logs_logic.npz").is_file()


# ---------------------------------------------------------------------------------------------
# No result lost: atomic writes, metadata, reproducibility.
# ---------------------------------------------------------------------------------------------
def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_json_write_is_atomic(tmp_path):
    path = tmp_path / "metrics.json"
    experiments.write_json(path, {"a": 1})
    with pytest.raises(TypeError):
        experiments.write_json(path, {"a": 2, "bad": object()})  # fails half-way through
    assert json.loads(path.read_text()) == {"a": 1}
    assert _leftovers(tmp_path) == []
    experiments.write_json(path, {"a": np.float64(3.0), "v": np.arange(2)})
    assert json.loads(path.read_text()) == {"a": 3.0, "v": [0, 1]}


def test_npz_write_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "logs.npz"
    experiments.write_npz(path, {"t": np.arange(3.0)})

    def crash(f, **arrays):
        f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", crash)
    with pytest.raises(OSError):
        experiments.write_npz(path, {"t": np.arange(5.0)})
    np.testing.assert_array_equal(np.load(path)["t"], np.arange(3.0))
    assert _leftovers(tmp_path) == []


def test_the_target_is_only_replaced_once_complete(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text("old")
    seen = {}

    def write(tmp):
        seen["tmp_dir"] = os.path.dirname(tmp)
        seen["target_during_write"] = path.read_text()
        with open(tmp, "w") as f:
            f.write("new")

    experiments._write_atomic(path, write)
    assert seen == {"tmp_dir": str(tmp_path), "target_during_write": "old"}  # same folder:
    assert path.read_text() == "new"  # os.replace is an atomic rename


VOLATILE = {"realtime_factor"}  # wall-clock numbers


def _noisy_scenario():
    s = _scenario(0.3, [FaultScenario("wrench_right", "noise", 0.1, 0.02, 10.0, [5])], seed=7)
    s.sensors.ft_force_std_n = 2.0
    s.sensors.imu_angle_std_rad = 1e-3
    s.sensors.encoder_std_rad = 1e-4
    return s


@pytest.fixture(scope="module")
def repeated_runs(tmp_path_factory):
    dirs = [tmp_path_factory.mktemp(f"repeat{i}") for i in range(2)]
    data = [experiments.run_scenario(_noisy_scenario(), d, progress=False, plots=False)
            for d in dirs]
    return dirs, data


def test_same_scenario_and_seed_give_identical_metrics(repeated_runs):
    dirs, _ = repeated_runs
    a, b = (json.loads((d / "metrics.json").read_text()) for d in dirs)
    assert {k: v for k, v in a.items() if k not in VOLATILE} == {
        k: v for k, v in b.items() if k not in VOLATILE}
    la, lb = (np.load(d / "logs_logic.npz") for d in dirs)
    assert sorted(la.files) == sorted(lb.files)
    for key in la.files:
        np.testing.assert_array_equal(la[key], lb[key], err_msg=key)


def test_metrics_carry_the_metadata(repeated_runs):
    dirs, _ = repeated_runs
    data = json.loads((dirs[0] / "metrics.json").read_text())
    meta = data["metadata"]
    for key in ("slopebal_drake", "drake", "numpy", "python", "git_commit", "git_dirty", "seed"):
        assert key in meta, key
    assert meta["drake"].startswith("1.") and meta["seed"] == 7
    assert meta["git_commit"] is None or len(meta["git_commit"]) == 40
    # outside a checkout both are unknown; inside one, the tree is either clean or not
    assert (meta["git_dirty"] is None) == (meta["git_commit"] is None)
    assert meta["git_dirty"] in (None, True, False)
    assert data["scenario"] == json.loads(json.dumps(dataclasses.asdict(_noisy_scenario())))
    assert data["scenario"]["faults"][0]["kind"] == "noise"

"""SpringSagCompensator: the low-pass of eq. ``tau_c d(delta_f)/dt = delta - delta_f`` and the
motor targets ``q_d - g delta_f``, alone and in the closed loop."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from slopebal_drake.robot import model as m
from slopebal_drake.systems.spring_sag_compensator import (
    SagCompensatorParams,
    SpringSagCompensator,
)

T = 1e-3


def _block(names, **kw):
    block = SpringSagCompensator(names, SagCompensatorParams(T=T, **kw))
    context = block.CreateDefaultContext()
    return block, context


def test_the_filtered_deflection_follows_a_step_as_backward_euler_predicts():
    """A constant deflection delta: after k updates delta_f = (1 - a^k) delta with
    a = tau_c / (tau_c + T) (backward Euler of the first-order low-pass), from 0."""
    tau_c, k = 0.05, 37
    names = list(reversed(m.JOINT_NAMES))  # an actuator order unlike JOINT_NAMES
    block, context = _block(names, time_constant_s=tau_c)
    rng = np.random.default_rng(3)
    delta = rng.uniform(-0.02, 0.02, m.NUM_JOINTS)
    block.GetInputPort("deflection").FixValue(context, delta)
    block.GetInputPort("desired_state_link").FixValue(context, np.zeros(2 * len(names)))
    simulator = Simulator(block, context)
    simulator.AdvanceTo((k - 0.5) * T)  # updates at 0, T, ..., (k - 1) T
    a = tau_c / (tau_c + T)
    expected = (1.0 - a ** k) * delta
    got = block.GetOutputPort("deflection_filtered").Eval(context)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)


def test_the_motor_targets_are_the_ik_angles_less_the_gain_times_the_filtered_deflection():
    """desired_state = [q_d - g delta_f (actuator order); v_d], with delta_f read in
    JOINT_NAMES order and permuted by joint name; the rates pass through unchanged."""
    names = list(reversed(m.JOINT_NAMES))
    gain = 0.6
    block, context = _block(names, gain=gain)
    rng = np.random.default_rng(4)
    delta_f = rng.uniform(-0.02, 0.02, m.NUM_JOINTS)
    context.SetDiscreteState(0, delta_f)
    u = rng.uniform(-1.0, 1.0, 2 * len(names))
    block.GetInputPort("desired_state_link").FixValue(context, u)
    block.GetInputPort("deflection").FixValue(context, np.zeros(m.NUM_JOINTS))
    out = block.GetOutputPort("desired_state").Eval(context)
    for i, name in enumerate(names):
        assert out[i] == pytest.approx(u[i] - gain * delta_f[m.JOINT_NAMES.index(name)],
                                       abs=1e-15)
    np.testing.assert_array_equal(out[len(names):], u[len(names):])


def test_a_non_finite_deflection_leaves_the_filter_where_it_was_and_is_counted():
    names = list(m.JOINT_NAMES)
    block, context = _block(names, time_constant_s=0.01)
    held = np.full(m.NUM_JOINTS, 0.01)
    context.SetDiscreteState(0, held)
    bad = held.copy()
    bad[5] = math.nan
    block.GetInputPort("deflection").FixValue(context, bad)
    block.GetInputPort("desired_state_link").FixValue(context, np.zeros(2 * len(names)))
    simulator = Simulator(block, context)
    simulator.AdvanceTo(2.5 * T)  # three updates
    np.testing.assert_array_equal(block.GetOutputPort("deflection_filtered").Eval(context), held)
    assert block.GetOutputPort("fault_count").Eval(context)[0] == 3


@pytest.mark.parametrize("field, value, allowed", [
    ("gain", 1.5, r"gain must be in \[0, 1\]"),
    ("gain", -0.1, r"gain must be in \[0, 1\]"),
    ("time_constant_s", 0.0, "time_constant_s"),
    ("T", -1e-3, "T"),
])
def test_out_of_range_parameters_are_refused_naming_the_field(field, value, allowed):
    with pytest.raises(ValueError, match=rf"SagCompensatorParams\.{allowed}"):
        SagCompensatorParams(**{field: value})


def test_unknown_joint_names_are_refused():
    with pytest.raises(ValueError, match="unknown joint names"):
        SpringSagCompensator(["l_knee", "not_a_joint"])


def _stand(enabled: bool, duration: float = 5.0):
    """flat_balance for ``duration`` s; the link-side angle's error against the IK's q_d, the
    springs' deflection (23, JOINT_NAMES order) [rad], and the true and commanded COM x in B
    [m] (ground truth, for evaluation), at the end."""
    from slopebal_drake.diagram import build_diagram
    from slopebal_drake.scenario import load_scenario

    s = load_scenario("flat_balance")
    s.controller.sag_compensation.enabled = enabled
    s.controller.sag_compensation.time_constant_s = 0.5
    loop = build_diagram(s)
    simulator = Simulator(loop.diagram)
    simulator.AdvanceTo(duration)
    root = simulator.get_context()
    plant, robot = loop.plant, loop.robot_on_board.robot
    q = plant.GetPositions(plant.GetMyContextFromRoot(root), robot)
    link_map = m.LinkSideMap(plant, robot)
    ctrl = loop.controller.diagram
    cc = ctrl.GetMyContextFromRoot(root)
    error = link_map.joint_positions(q) - ctrl.GetOutputPort("ik.q_d").Eval(cc)
    com_true = loop.sensors.ground_truth.GetOutputPort("summary").Eval(
        loop.sensors.ground_truth.GetMyContextFromRoot(root))
    from slopebal_drake.sensors.ground_truth import SUMMARY_FIELDS

    com_x = com_true[SUMMARY_FIELDS.index("com_B_x")]
    com_x_d = ctrl.GetOutputPort("admittance.p_BCom_d").Eval(cc)[0]
    return error, link_map.spring_deflections(q), com_x, com_x_d


#: Joints whose spring carries a load standing (|deflection| > 1 mrad): knee, ankle pitch,
#: waist pitch, shoulder pitch, elbow.
LOADED = ("l_knee", "r_knee", "l_ankle_pitch", "r_ankle_pitch", "waist_pitch",
          "l_shoulder_pitch", "r_shoulder_pitch", "l_elbow", "r_elbow")


@pytest.fixture(scope="module")
def stands():
    return {enabled: _stand(enabled) for enabled in (False, True)}


def test_uncompensated_joints_sag_by_the_spring_and_the_motor_pd_in_series(stands):
    """Statics of a spring K behind a motor PD k_p: the load tau = K delta also bends the
    motor's PD by tau / k_p, so the link sits delta (1 + K / k_p) off the command."""
    error, delta, _, _ = stands[False]
    for name in LOADED:
        i = m.JOINT_NAMES.index(name)
        assert abs(delta[i]) > 1e-3, (name, delta[i])
        ratio = m.SEA_STIFFNESS[name] / m.JOINT_GAINS[name].kp
        assert error[i] == pytest.approx(delta[i] * (1.0 + ratio), rel=0.02), name


def test_compensation_leaves_only_the_motor_pds_yield(stands):
    """With the deflection taken off the motor target the link sits delta K / k_p off the
    command (the motor PD's yield, which the block does not measure): the spring's share, at
    least 85 % of the uncompensated sag, is gone (what is left of it: the filter's lag behind a
    deflection that still drifts as the robot leans to its new rest)."""
    error, delta, _, _ = stands[True]
    error0, delta0, _, _ = stands[False]
    for name in LOADED:
        i = m.JOINT_NAMES.index(name)
        ratio = m.SEA_STIFFNESS[name] / m.JOINT_GAINS[name].kp
        assert abs(error[i] - delta[i] * ratio) < 0.15 * abs(error0[i]), (
            name, error[i], delta[i] * ratio, error0[i])


def test_compensation_brings_the_resting_com_to_the_commanded_one(stands):
    """The point of it: the uncompensated robot rests with its COM behind the admittance's
    reference (the springs' sag the IK does not know about); compensated, the gap closes to a
    third or less."""
    _, _, com0, com0_d = stands[False]
    _, _, com1, com1_d = stands[True]
    gap0, gap1 = com0_d - com0, com1_d - com1
    assert gap0 > 0.005, gap0  # [m], the sagged robot rests behind its reference
    assert abs(gap1) < abs(gap0) / 3, (gap0, gap1)


@pytest.fixture(scope="module")
def strikes_at_0_80():
    """Experiment I at 0.80 m/s, the logic variant, without and with the compensation (its
    default 1 s time constant), until 3.5 s after the strike."""
    from slopebal_drake.diagram import build_diagram
    from slopebal_drake.experiments import impact_time
    from slopebal_drake.run import simulate
    from slopebal_drake.scenario import load_scenario
    from slopebal_drake.sweep import apply_settings

    runs = {}
    for enabled in (False, True):
        s = load_scenario("experiment_I")
        apply_settings(s, [("impact_speed_m_s", 0.80),
                           ("controller.sag_compensation.enabled", int(enabled))])
        s.duration_s = impact_time(s) + 3.5
        runs[enabled] = (s, simulate(build_diagram(s, estimator_mode="logic"), s.duration_s,
                                     progress=False))
    return runs


def test_taking_the_sag_out_lets_the_logic_variant_survive_a_strike_it_falls_to_without(
        strikes_at_0_80):
    """The rest-margin explanation of Experiment I's limit (docs/experiment_I.md): the limit is
    about 15 1/s times the distance from the resting COM to the heel edge, and the sag puts
    that COM 1.3 cm behind the ankles (limit 0.703 m/s, falls at 0.721).  With the sag taken
    out the COM rests about 0.2 cm behind them, which at the same rate gives about 0.87 m/s:
    at 0.80 m/s the uncompensated robot falls and the compensated one recovers within the
    paper's 3 s with its estimate held near flat."""
    from slopebal_drake import metrics as mt
    from slopebal_drake.experiments import impact_time

    _, plain = strikes_at_0_80[False]
    s, compensated = strikes_at_0_80[True]
    assert plain.fell
    assert not compensated.fell
    m_ = mt.impact_metrics(compensated.logs, impact_time(s), compensated.fell)
    assert m_["recovery_time_s"] is not None and m_["recovery_time_s"] <= 3.0
    assert np.max(np.abs(compensated.logs["alpha_est"])) < math.radians(0.5)


def test_with_the_compensation_the_controller_still_reads_only_sensors():
    """The compensated controller has one more input, the springs' deflection, and it comes
    from the encoders (their port ``deflection``); the other inputs are as without it."""
    from slopebal_drake.controller import DEFLECTION_INPUT, SENSOR_INPUTS
    from slopebal_drake.diagram import build_diagram
    from slopebal_drake.scenario import load_scenario

    s = load_scenario("flat_balance")
    s.controller.sag_compensation.enabled = True
    loop = build_diagram(s)
    ctrl = loop.controller.diagram
    names = [ctrl.get_input_port(i).get_name() for i in range(ctrl.num_input_ports())]
    assert sorted(names) == sorted([*SENSOR_INPUTS, DEFLECTION_INPUT])
    sensors = {loop.sensors.ft, loop.sensors.imu, loop.sensors.encoders}
    for (system, index), (source, port) in loop.diagram.connection_map().items():
        if system is ctrl:
            assert source in sensors, f"controller input {index} fed by {source.get_name()}"
            if ctrl.get_input_port(index).get_name() == DEFLECTION_INPUT:
                assert source is loop.sensors.encoders
                assert source.get_output_port(port).get_name() == "deflection"


def test_with_sensing_latency_the_deflection_is_late_too():
    """sensors.latency_s delays every signal the controller reads, the deflection included:
    the controller's deflection input is the latency block's output of that name."""
    from slopebal_drake.controller import DEFLECTION_INPUT
    from slopebal_drake.diagram import build_diagram
    from slopebal_drake.scenario import load_scenario

    s = load_scenario("flat_balance")
    s.controller.sag_compensation.enabled = True
    s.sensors.latency_s = 3e-3
    loop = build_diagram(s)
    ctrl = loop.controller.diagram
    index = ctrl.GetInputPort(DEFLECTION_INPUT).get_index()
    source, port = loop.diagram.connection_map()[(ctrl, index)]
    assert source.get_name() == "sensor_latency"
    assert source.get_output_port(port).get_name() == "deflection"
    simulator = Simulator(loop.diagram)
    simulator.AdvanceTo(0.05)  # it runs


def test_deflection_noise_reaches_the_compensation_seeded_on_the_springs_only():
    """sensors.deflection_std_rad: the deflection the controller reads is the springs' own
    plus seeded noise of that std at the series-elastic joints, none at the rigid ones."""
    from slopebal_drake.controller import DEFLECTION_INPUT
    from slopebal_drake.diagram import build_diagram
    from slopebal_drake.scenario import load_scenario

    std, times = 1e-3, np.arange(2000) * 1e-3

    def read(noise_std):
        s = load_scenario("flat_balance")
        s.controller.sag_compensation.enabled = True
        s.sensors.deflection_std_rad = noise_std
        loop = build_diagram(s)
        root = loop.diagram.CreateDefaultContext()
        ctrl = loop.controller.diagram
        port, ctx = ctrl.GetInputPort(DEFLECTION_INPUT), ctrl.GetMyContextFromRoot(root)
        out = []
        for t in times:
            root.SetTime(t)
            out.append(port.Eval(ctx).copy())
        plant = loop.robot_on_board.plant
        robot = loop.robot_on_board.robot
        sea = np.array([plant.HasJointNamed(n + m.MOTOR_SUFFIX, robot) for n in m.JOINT_NAMES])
        return np.array(out), sea

    clean, sea = read(0.0)
    noisy, _ = read(std)
    noise = noisy - clean
    assert np.all(clean == clean[0]) and sea.sum() >= 10
    assert np.all(noise[:, ~sea] == 0.0)
    np.testing.assert_allclose(noise[:, sea].std(axis=0), std, rtol=0.1)
    np.testing.assert_array_equal(noisy, read(std)[0])  # seeded: the same scenario, the same


def test_a_run_with_the_compensation_says_so_in_its_table(tmp_path, capsys):
    """A what-if controller's numbers must not pass for the paper's: the printed table names
    the compensation and its settings before the numbers."""
    import json

    from slopebal_drake import cli

    status = cli.main(["run", "flat_balance", "--out", str(tmp_path / "out"), "--duration",
                       "0.05", "--quiet", "--set", "controller.sag_compensation.enabled=1",
                       "--set", "controller.sag_compensation.time_constant_s=0.5"])
    out = capsys.readouterr().out
    assert status == 0
    assert "spring-sag compensation" in out and "on (time constant 0.5 s, gain 1)" in out
    data = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert data["scenario"]["controller"]["sag_compensation"] == {
        "enabled": True, "time_constant_s": 0.5, "gain": 1.0}

"""ComInverseKinematics on its ports, checked by forward kinematics of a separate plant.

The checks use a fresh rigid-URDF plant and its own ``CalcCenterOfMassPositionInWorld`` /
``CalcRelativeTransform`` on the ``q_d`` output (23 link-side angles).  ``q_d`` does not carry the
pelvis pose, so the test places the pelvis at the identity and defines ``B`` from the *left*
foot's stance pose (``X_BL`` = translation ``(0, 0.0726, 0.025)``); the right foot, the COM and
the pelvis are then compared with their targets in that ``B``.  The system's own state (pelvis
pose included) is checked against the absolute targets as well.
"""

import math

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex
from pydrake.systems.analysis import Simulator

from slopebal_drake.robot import model as m
from slopebal_drake.systems.com_inverse_kinematics import (
    ComIkParams,
    ComInverseKinematics,
    solve_com_posture,
)

RNG_SEED = 31337
COM_TOL = 0.5e-3  # [m], acceptance
FOOT_POS_TOL = 0.1e-3  # [m]
FOOT_ANGLE_TOL = math.radians(0.1)  # [rad]
# The F/T origins in B with the feet flat at the nominal stance (data sheet: legs at
# y = +-0.0726 m, sensor 0.065 m below the ankle, ankle 0.09 m above the sole), typed here
# rather than read from the model the IK takes its targets from [m].
P_BS_LEFT = np.array([0.0, 0.0726, 0.09 - 0.065])
P_BS_RIGHT = np.array([0.0, -0.0726, 0.09 - 0.065])


class _Fk:
    """Forward kinematics of link-side angles on an independent rigid plant."""

    def __init__(self):
        self.plant, self.robot = m.make_controller_plant()
        self.context = self.plant.CreateDefaultContext()
        self.W = self.plant.world_frame()
        self.left = self.plant.GetFrameByName("l_foot", self.robot)
        self.right = self.plant.GetFrameByName("r_foot", self.robot)
        self.pelvis = self.plant.GetFrameByName("pelvis", self.robot)

    def in_left_foot_base(self, q):
        """(X_BR, p_BCom, R_BP) with B defined from the left foot's stance pose."""
        plant, ctx = self.plant, self.context
        plant.SetFreeBodyPose(ctx, plant.GetBodyByName("pelvis", self.robot), RigidTransform())
        m.set_joint_posture(plant, ctx, self.robot, q)
        X_WL = plant.CalcRelativeTransform(ctx, self.W, self.left)
        X_WB = X_WL.multiply(RigidTransform(P_BS_LEFT).inverse())
        X_BW = X_WB.inverse()
        X_BR = X_BW.multiply(plant.CalcRelativeTransform(ctx, self.W, self.right))
        p_BCom = X_BW.multiply(plant.CalcCenterOfMassPositionInWorld(ctx))
        R_BP = X_BW.rotation().multiply(
            plant.CalcRelativeTransform(ctx, self.W, self.pelvis).rotation()
        )
        return X_BR, p_BCom, R_BP

    def absolute(self, q_ik):
        """(X_BL, X_BR, p_BCom, R_BP) from full IK positions (world = B)."""
        plant, ctx = self.plant, self.context
        plant.SetPositions(ctx, q_ik)
        return (
            plant.CalcRelativeTransform(ctx, self.W, self.left),
            plant.CalcRelativeTransform(ctx, self.W, self.right),
            plant.CalcCenterOfMassPositionInWorld(ctx),
            plant.CalcRelativeTransform(ctx, self.W, self.pelvis).rotation(),
        )


def _angle(R_a, R_b):
    return RotationMatrix(R_a).InvertAndCompose(RotationMatrix(R_b)).ToAngleAxis().angle()


def _reference_sweep(rng, c0, n):
    """Smooth seeded COM and waist references covering the working envelope."""
    t = np.arange(n) / n
    amp = np.array([0.02, 0.01, 0.0025, 0.05, 0.1])  # x, y, z [m]; roll, pitch [rad]
    freq = rng.uniform(1.0, 3.0, size=5)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=5)
    s = amp * np.sin(2.0 * np.pi * np.outer(t, freq) + phase)
    s[:, 2] -= 0.0025  # COM height within [-5, 0] mm of nominal
    refs = []
    for row in s:
        R = RollPitchYaw(row[3], row[4], 0.0).ToRotationMatrix()
        refs.append((c0 + row[:3], R.ToQuaternion().wxyz()))
    return refs


@pytest.fixture(scope="module")
def ik():
    return ComInverseKinematics()


@pytest.fixture(scope="module")
def fk():
    return _Fk()


def _stepper(system):
    context = system.CreateDefaultContext()
    simulator = Simulator(system, context)
    simulator.Initialize()
    T = system.params.T

    def step(p_BCom_d, quat):
        system.get_p_BCom_d_input_port().FixValue(context, p_BCom_d)
        system.get_R_body_input_port().FixValue(context, quat)
        simulator.AdvanceTo(context.get_time() + T)

    return context, step


def test_sweep_meets_accuracy_warm_started(ik, fk):
    rng = np.random.default_rng(RNG_SEED)
    context, step = _stepper(ik)
    ik.reset_stats()
    worst = np.zeros(6)
    refs = _reference_sweep(rng, ik.p_BCom_nominal, 150)
    for p_target, quat in refs:
        step(p_target, quat)
        R_target = RotationMatrix(Quaternion(quat))
        q_d = ik.get_q_d_output_port().Eval(context)
        X_BR, p_BCom, R_BP = fk.in_left_foot_base(q_d)
        e_com = np.linalg.norm(p_BCom - p_target)
        e_foot = np.linalg.norm(X_BR.translation() - P_BS_RIGHT)
        e_foot_angle = X_BR.rotation().ToAngleAxis().angle()
        e_waist = _angle(R_target, R_BP)
        X_BL, X_BR_abs, p_abs, R_abs = fk.absolute(ik.q_ik(context))
        e_abs = max(
            np.linalg.norm(X_BL.translation() - P_BS_LEFT),
            np.linalg.norm(X_BR_abs.translation() - P_BS_RIGHT),
        )
        e_abs_angle = max(
            X_BL.rotation().ToAngleAxis().angle(), X_BR_abs.rotation().ToAngleAxis().angle()
        )
        worst = np.maximum(
            worst,
            [
                max(e_com, np.linalg.norm(p_abs - p_target)),
                max(e_foot, e_abs),
                max(e_foot_angle, e_abs_angle),
                _angle(R_target, R_abs),
                ik.get_ik_failures_output_port().Eval(context)[0],
                e_waist,
            ],
        )
    stats = ik.timing_stats()
    print(
        f"\nComIK sweep ({len(refs)} ticks): worst COM {worst[0]:.2e} m, feet {worst[1]:.2e} m "
        f"{math.degrees(worst[2]):.2e} deg, waist {math.degrees(worst[3]):.2e} deg (bound "
        f"{math.degrees(ik.params.waist_angle_bound):.2e}); wall median "
        f"{stats['wall_median'] * 1e3:.2f} ms p99 {stats['wall_p99'] * 1e3:.2f} ms max "
        f"{stats['wall_max'] * 1e3:.2f} ms (SNOPT median {stats['snopt_median'] * 1e3:.2f} ms)"
    )
    assert worst[4] == 0.0
    assert worst[0] < COM_TOL
    assert worst[1] < FOOT_POS_TOL
    assert worst[2] < FOOT_ANGLE_TOL
    assert worst[3] <= ik.params.waist_angle_bound + 1e-9
    # In the left-foot-defined B the left foot's own angle error adds to the waist's.
    assert worst[5] <= ik.params.waist_angle_bound + worst[2]


def test_out_of_reach_is_counted_and_previous_solution_held(ik):
    context, step = _stepper(ik)
    c0 = ik.p_BCom_nominal
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    step(c0 + [0.01, 0.005, -0.002], identity)
    held_q = ik.get_q_d_output_port().Eval(context).copy()
    held_state = ik.get_desired_state_output_port().Eval(context).copy()
    assert ik.get_ik_failures_output_port().Eval(context)[0] == 0.0
    step(c0 + [0.3, 0.0, 0.0], identity)  # COM 0.3 m forward: out of reach
    assert ik.get_ik_failures_output_port().Eval(context)[0] == 1.0
    np.testing.assert_array_equal(ik.get_q_d_output_port().Eval(context), held_q)
    desired = ik.get_desired_state_output_port().Eval(context)
    np.testing.assert_array_equal(desired[:23], held_state[:23])
    np.testing.assert_array_equal(desired[23:], np.zeros(23))
    step(c0 + [0.3, 0.0, 0.0], identity)
    assert ik.get_ik_failures_output_port().Eval(context)[0] == 2.0
    np.testing.assert_array_equal(ik.get_q_d_output_port().Eval(context), held_q)


def test_desired_state_in_actuator_order_with_backward_difference_rate():
    rng = np.random.default_rng(RNG_SEED + 1)
    names = list(rng.permutation(m.JOINT_NAMES))
    system = ComInverseKinematics(actuated_joint_names=names)
    context, step = _stepper(system)
    c0 = system.p_BCom_nominal
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    step(c0 + [0.005, 0.0, 0.0], identity)
    q_prev = system.get_q_d_output_port().Eval(context).copy()
    step(c0 + [0.006, -0.001, -0.001], identity)
    q_d = system.get_q_d_output_port().Eval(context)
    desired = system.get_desired_state_output_port().Eval(context)
    index = [m.JOINT_NAMES.index(n) for n in names]
    np.testing.assert_array_equal(desired[:23], q_d[index])
    np.testing.assert_allclose(desired[23:], (q_d - q_prev)[index] / system.params.T, atol=1e-9)


def test_lowpass_rate_is_the_backward_difference_through_a_first_order_filter():
    """``velocity="lowpass"``: ``v_d(i) = a v_d(i-1) + (1 - a) (q_d(i) - q_d(i-1)) / T`` with
    ``a = exp(-2 pi f_c T)``, from ``v_d = 0`` at rest; recomputed here from the q_d the block
    outputs over four ticks of a moving COM reference."""
    fc = 5.0
    system = ComInverseKinematics(params=ComIkParams(velocity="lowpass", velocity_cutoff_hz=fc))
    context, step = _stepper(system)
    c0 = system.p_BCom_nominal
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    T = system.params.T
    a = math.exp(-2.0 * math.pi * fc * T)
    q_prev = system.get_q_d_output_port().Eval(context).copy()
    v = np.zeros(23)
    for k in range(1, 5):
        step(c0 + [0.002 * k, -0.001 * k, 0.0], identity)
        q_d = system.get_q_d_output_port().Eval(context).copy()
        v = a * v + (1.0 - a) * (q_d - q_prev) / T
        q_prev = q_d
        desired = system.get_desired_state_output_port().Eval(context)
        np.testing.assert_allclose(desired[23:], v, atol=1e-9)
    assert np.abs(v).max() > 1e-3  # it moved: a wrong filter would show


@pytest.mark.parametrize("fc", [0.0, 500.0, float("nan")])
def test_a_lowpass_cutoff_outside_zero_to_nyquist_is_refused(fc):
    with pytest.raises(ValueError, match="velocity_cutoff_hz"):
        ComIkParams(velocity="lowpass", velocity_cutoff_hz=fc)


@pytest.mark.parametrize("variant", m.VARIANTS)
def test_desired_state_matches_simulation_plant_layout(ik, variant):
    plant = MultibodyPlant(0.0)
    robot = m.add_robot(plant, variant)
    plant.Finalize()
    system = ComInverseKinematics(actuated_joint_names=m.actuated_joint_names(plant, robot))
    context = system.CreateDefaultContext()
    q_d = system.get_q_d_output_port().Eval(context)
    desired = system.get_desired_state_output_port().Eval(context)
    for i in range(plant.num_actuators()):  # actuator i drives joint J (or J's motor, "J_motor")
        joint = plant.get_joint_actuator(JointActuatorIndex(i)).joint().name()
        assert desired[i] == q_d[list(m.JOINT_NAMES).index(joint.removesuffix("_motor"))]
    np.testing.assert_array_equal(desired[plant.num_actuators():], 0.0)  # at rest


def test_initial_state_is_nominal_posture(ik):
    context = ik.CreateDefaultContext()
    np.testing.assert_allclose(
        ik.get_q_d_output_port().Eval(context), m.nominal_posture_vector(), atol=1e-12
    )
    # the rigid model's COM in the nominal posture, in the B of the left foot's stance pose
    p_BCom = _Fk().in_left_foot_base(m.nominal_posture_vector())[1]
    np.testing.assert_allclose(ik.p_BCom_nominal, p_BCom, atol=1e-12)


def test_solve_com_posture_at_nominal_com_returns_nominal_posture():
    q = solve_com_posture(m.nominal_com_in_base())
    np.testing.assert_allclose(q, m.nominal_posture_vector(), atol=1e-5)


def test_solve_com_posture_out_of_reach_raises():
    with pytest.raises(RuntimeError, match="no solution"):
        solve_com_posture(m.nominal_com_in_base() + [0.3, 0.0, 0.0])


def test_initialize_at_sets_state_to_the_solution(ik, fk):
    context = ik.CreateDefaultContext()
    target = ik.p_BCom_nominal + [-0.01, 0.004, -0.003]
    quat = RollPitchYaw(0.02, -0.05, 0.0).ToQuaternion().wxyz()
    ik.initialize_at(context, target, quat)
    _, _, p_BCom, _ = fk.absolute(ik.q_ik(context))
    assert np.linalg.norm(p_BCom - target) < COM_TOL
    assert ik.get_ik_failures_output_port().Eval(context)[0] == 0.0


def test_outputs_are_not_direct_feedthrough(ik):
    for i in range(ik.num_input_ports()):
        for o in range(ik.num_output_ports()):
            assert not ik.HasDirectFeedthrough(i, o)


@pytest.mark.parametrize(
    "field, value",
    [
        ("T", 0.0),
        ("waist_quaternion_tol", 0.0),
        ("waist_quaternion_tol", 0.5),
        ("check_com_tol", -1e-4),
        ("major_iterations_limit", 0),
        ("major_iterations_limit", math.inf),  # not int()'s OverflowError
        ("newton_max_iterations", math.nan),  # not int()'s "cannot convert float NaN"
        ("newton_max_iterations", 2.5),
        ("newton_max_iterations", None),
        ("velocity", "central"),
    ],
)
def test_bad_params_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ComIkParams(**{field: value})

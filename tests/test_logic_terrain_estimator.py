"""LogicTerrainEstimator (eqs. 17-21) on its ports.

Expected alpha^foot comes from the world poses of the feet of a floating robot placed in the
world by this test (the IMU quaternion is read from that same pose), then eqs. (18), (19) written
out here; the gate is the region test of eq. (21) with the paper's numbers typed in here.
"""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from slopebal_drake.robot.model import (
    JOINT_NAMES,
    make_controller_plant,
    nominal_posture_vector,
    pelvis_pose_for_stance,
    set_joint_posture,
)
from slopebal_drake.systems import EstimatorParams, LogicTerrainEstimator, load_params

RNG_SEED = 55
REGION = dict(x=(-0.03, 0.10), y=(-0.095, 0.095))  # paper Sec. II-B, inclusive


@pytest.fixture(scope="module")
def world():
    """A floating copy of the rigid robot to place in W (independent of the estimator's)."""
    plant, instance = make_controller_plant()
    return plant, instance, plant.CreateDefaultContext()


@pytest.fixture(scope="module")
def kin_plant():
    plant, _ = make_controller_plant()
    return plant


def _place(world, R_WP, q):
    """Put the pelvis at orientation R_WP with joint angles q; return (imu wxyz, alpha_foot)."""
    plant, instance, ctx = world
    set_joint_posture(plant, ctx, instance, q)
    plant.SetFreeBodyPose(ctx, plant.GetBodyByName("pelvis"), RigidTransform(R_WP, [0, 0, 1]))
    return _sense(world)


def _sense(world):
    plant, _, ctx = world
    imu = plant.GetBodyByName("imu").EvalPoseInWorld(ctx).rotation().ToQuaternion().wxyz()
    k = sum(
        plant.GetBodyByName(f).EvalPoseInWorld(ctx).rotation().matrix()[:, 2]
        for f in ("l_foot", "r_foot")
    )
    k_b = k / np.linalg.norm(k)  # (18)
    alpha = np.array([math.atan2(-k_b[1], k_b[2]), math.atan2(k_b[0], k_b[2])])  # (19)
    return imu, alpha


def _inside(cop):
    return REGION["x"][0] <= cop[0] <= REGION["x"][1] and REGION["y"][0] <= cop[1] <= REGION["y"][1]


def _step(s, ctx, imu, q, cop):
    s.get_imu_orientation_input_port().FixValue(ctx, imu)
    s.get_q_input_port().FixValue(ctx, q)
    s.get_p_cop_input_port().FixValue(ctx, cop)
    xd = s.EvalUniquePeriodicDiscreteUpdate(ctx)
    ctx.SetDiscreteState(0, xd.get_vector(0).CopyToVector())
    return (
        s.get_alpha_est_output_port().Eval(ctx).copy(),
        s.get_alpha_foot_output_port().Eval(ctx).copy(),
        s.get_gate_output_port().Eval(ctx)[0],
    )


def _random_pose(rng, q_nom):
    R = RotationMatrix(RollPitchYaw(rng.uniform(-0.3, 0.3, 3)))
    q = q_nom + rng.normal(0.0, 0.05, size=q_nom.size)
    return R, q


def test_ports(kin_plant):
    s = LogicTerrainEstimator(kin_plant)
    assert [(s.get_input_port(i).get_name(), s.get_input_port(i).size()) for i in range(3)] == [
        ("imu_orientation", 4),
        ("q", 23),
        ("p_cop", 2),
    ]
    assert [(s.get_output_port(i).get_name(), s.get_output_port(i).size()) for i in range(3)] == [
        ("alpha_est", 2),
        ("alpha_foot", 2),
        ("gate", 1),
    ]
    assert s.joint_names == JOINT_NAMES
    assert not s.HasAnyDirectFeedthrough()
    assert s.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == pytest.approx(1e-3)
    assert s.get_gate_output_port().get_index() == 2


def test_alpha_foot_from_imu_and_joint_angles(world, kin_plant):
    """(17)-(19) on 300 random pelvis orientations and postures, against world kinematics."""
    rng = np.random.default_rng(RNG_SEED)
    s = LogicTerrainEstimator(kin_plant, EstimatorParams(mode="always_update"))
    ctx = s.CreateDefaultContext()
    q_nom = nominal_posture_vector()
    for _ in range(300):
        imu, alpha = _place(world, *_random_pose(rng, q_nom))
        est, foot, gate = _step(s, ctx, imu, _place_q(world), [0.5, 0.5])
        np.testing.assert_allclose(foot, alpha, atol=1e-12)
        np.testing.assert_array_equal(est, foot)
        assert gate == 1.0


def _place_q(world):
    """The link-side joint angles of the placed robot, in JOINT_NAMES order (the encoders)."""
    plant, _, ctx = world
    return np.array([plant.GetJointByName(n).get_angle(ctx) for n in JOINT_NAMES])


def test_feet_flat_on_a_tilted_board(world, kin_plant):
    """Nominal stance with B at R_WB = Rx(a) Ry(b): alpha^foot is (19) of B's z axis; pure pitch
    gives alpha_y = b, pure roll alpha_x = a (paper notes: front edge down is alpha_y > 0)."""
    plant, instance, ctx = world
    s = LogicTerrainEstimator(kin_plant, EstimatorParams(mode="always_update"))
    c = s.CreateDefaultContext()
    q = nominal_posture_vector()
    set_joint_posture(plant, ctx, instance, q)
    for a, b in [(0.0, 0.2), (0.0, -0.244), (0.15, 0.0), (-0.3, 0.0), (0.2, -0.25)]:
        R_WB = RotationMatrix.MakeXRotation(a) @ RotationMatrix.MakeYRotation(b)
        X_WP = pelvis_pose_for_stance(plant, ctx, instance, RigidTransform(R_WB, [0, 0, 0]))
        plant.SetFreeBodyPose(ctx, plant.GetBodyByName("pelvis"), X_WP)
        imu, _ = _sense(world)
        _, foot, _ = _step(s, c, imu, q, [0.0, 0.0])
        k = R_WB.matrix()[:, 2]
        np.testing.assert_allclose(
            foot, [math.atan2(-k[1], k[2]), math.atan2(k[0], k[2])], atol=1e-9
        )
        if a == 0.0:
            assert foot[1] == pytest.approx(b, abs=1e-9) and foot[0] == pytest.approx(0, abs=1e-9)
        if b == 0.0:
            assert foot[0] == pytest.approx(a, abs=1e-9) and foot[1] == pytest.approx(0, abs=1e-9)


def test_logic_gate_on_random_sequences(world, kin_plant):
    """400 steps, COP in and out of the region: follow alpha_foot inside, hold exactly outside."""
    rng = np.random.default_rng(RNG_SEED + 1)
    s = LogicTerrainEstimator(kin_plant)
    ctx = s.CreateDefaultContext()
    q_nom = nominal_posture_vector()
    est_prev = np.zeros(2)
    n_in = 0
    for i in range(400):
        imu, alpha = _place(world, *_random_pose(rng, q_nom))
        cop = rng.uniform([-0.08, -0.14], [0.15, 0.14])
        if i % 17 == 0:  # exactly on an edge: inside (inclusive bounds)
            cop = [REGION["x"][i % 2], rng.uniform(*REGION["y"])]
        est, foot, gate = _step(s, ctx, imu, _place_q(world), cop)
        np.testing.assert_allclose(foot, alpha, atol=1e-12)
        if _inside(cop):
            n_in += 1
            np.testing.assert_array_equal(est, foot)
            assert gate == 1.0
        else:
            np.testing.assert_array_equal(est, est_prev)
            assert gate == 0.0
        est_prev = est
    assert 100 < n_in < 300


@pytest.mark.parametrize(
    "cop_out",
    [
        [REGION["x"][0] - 1e-6, 0.0],  # behind x-
        [REGION["x"][1] + 1e-6, 0.0],  # ahead of x+
        [0.02, REGION["y"][0] - 1e-6],  # right of y-
        [0.02, REGION["y"][1] + 1e-6],  # left of y+
    ],
)
def test_holds_while_cop_outside_each_edge(world, kin_plant, cop_out):
    rng = np.random.default_rng(RNG_SEED + 2)
    s = LogicTerrainEstimator(kin_plant)
    ctx = s.CreateDefaultContext()
    q_nom = nominal_posture_vector()
    imu, alpha = _place(world, *_random_pose(rng, q_nom))
    est0, _, gate = _step(s, ctx, imu, _place_q(world), [0.02, 0.0])  # inside: follows
    np.testing.assert_allclose(est0, alpha, atol=1e-12)
    assert gate == 1.0
    for _ in range(50):
        imu, alpha = _place(world, *_random_pose(rng, q_nom))
        est, foot, gate = _step(s, ctx, imu, _place_q(world), cop_out)
        np.testing.assert_array_equal(est, est0)
        np.testing.assert_allclose(foot, alpha, atol=1e-12)
        assert gate == 0.0
    edge = [min(max(cop_out[0], REGION["x"][0]), REGION["x"][1]),
            min(max(cop_out[1], REGION["y"][0]), REGION["y"][1])]
    est, foot, gate = _step(s, ctx, imu, _place_q(world), edge)  # back on the edge: follows
    np.testing.assert_array_equal(est, foot)
    assert gate == 1.0


def test_always_update_and_none_modes(world, kin_plant):
    rng = np.random.default_rng(RNG_SEED + 3)
    always = LogicTerrainEstimator(kin_plant, EstimatorParams(mode="always_update"))
    never = LogicTerrainEstimator(kin_plant, EstimatorParams(mode="none",
                                                             alpha_est_init=(0.01, -0.02)))
    c_a, c_n = always.CreateDefaultContext(), never.CreateDefaultContext()
    q_nom = nominal_posture_vector()
    for _ in range(200):
        imu, alpha = _place(world, *_random_pose(rng, q_nom))
        cop = rng.uniform([-0.3, -0.3], [0.3, 0.3])
        est, foot, gate = _step(always, c_a, imu, _place_q(world), cop)
        np.testing.assert_array_equal(est, foot)
        np.testing.assert_allclose(foot, alpha, atol=1e-12)
        assert gate == 1.0
        est, foot, gate = _step(never, c_n, imu, _place_q(world), cop)
        np.testing.assert_array_equal(est, [0.01, -0.02])
        assert gate == 0.0


def test_invalid_quaternion_holds(world, kin_plant):
    s = LogicTerrainEstimator(kin_plant, EstimatorParams(mode="always_update"))
    ctx = s.CreateDefaultContext()
    s.set_initial_state(ctx, alpha_est=[0.1, 0.2], alpha_foot=[0.3, 0.4])
    est, foot, gate = _step(s, ctx, np.zeros(4), nominal_posture_vector(), [0.0, 0.0])
    np.testing.assert_array_equal(est, [0.1, 0.2])
    np.testing.assert_array_equal(foot, [0.3, 0.4])
    assert gate == 0.0
    # A non-unit quaternion is normalised: twice a rotated pelvis's quaternion gives that
    # pose's (19) (an unnormalised rotation would scale the feet's axes and bend the angles).
    imu, alpha = _place(world, RotationMatrix(RollPitchYaw(0.1, -0.2, 0.3)),
                        nominal_posture_vector())
    est, foot, gate = _step(s, ctx, 2.0 * np.asarray(imu), _place_q(world), [0.0, 0.0])
    assert np.abs(alpha).max() > 0.05  # a tilted pose, where normalising matters
    np.testing.assert_allclose(foot, alpha, atol=1e-12)
    assert gate == 1.0


def test_scalar_conversion(kin_plant):
    s = LogicTerrainEstimator(kin_plant)
    ad = s.ToAutoDiffXd()
    assert ad is not None
    c, c_ad = s.CreateDefaultContext(), ad.CreateDefaultContext()
    imu = RotationMatrix(RollPitchYaw(0.1, -0.2, 0.3)).ToQuaternion().wxyz()
    for sys_, ctx in ((s, c), (ad, c_ad)):
        sys_.get_input_port(0).FixValue(ctx, imu)
        sys_.get_input_port(1).FixValue(ctx, nominal_posture_vector())
        sys_.get_input_port(2).FixValue(ctx, np.array([0.0, 0.0]))
    x = s.EvalUniquePeriodicDiscreteUpdate(c).get_vector(0).CopyToVector()
    x_ad = ad.EvalUniquePeriodicDiscreteUpdate(c_ad).get_vector(0).CopyToVector()
    np.testing.assert_allclose([v.value() for v in x_ad], x, atol=1e-14)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(x_cop_minus=-0.06), "x_cop_minus"),  # on the polygon edge: not strictly inside
        (dict(x_cop_minus=-0.10), "x_cop_minus"),
        (dict(x_cop_plus=0.13), "x_cop_plus"),
        (dict(y_cop_minus=-0.2), "y_cop_minus"),
        (dict(y_cop_plus=0.123), "y_cop_plus"),
        (dict(x_cop_minus=0.05, x_cop_plus=0.04), "x_cop_minus"),
        (dict(mode="sometimes"), "mode"),
        (dict(T=-1e-3), r"\.T "),
        (dict(x_cop_plus=float("nan")), "x_cop_plus"),
        (dict(x_cop_plus=None), "x_cop_plus"),  # not float()'s TypeError naming nothing
        (dict(y_cop_min="edge"), "y_cop_min"),
    ],
)
def test_bad_parameters(kwargs, field):
    with pytest.raises(ValueError, match=field):
        EstimatorParams(**kwargs)


def test_region_may_be_a_single_line_and_yaml():
    p = load_params(EstimatorParams, data="mode: always_update\nx_cop_minus: 0.0\nx_cop_plus: 0.0")
    assert p.mode == "always_update" and p.in_region(0.0, 0.0) and not p.in_region(1e-9, 0.0)

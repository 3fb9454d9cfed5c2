"""FootForceTorqueResultant (eq. 16) on its ports, against r x f sums computed here."""

import math

import numpy as np
import pytest

from slopebal_drake.systems import (
    FootForceTorqueParams,
    FootForceTorqueResultant,
    load_params,
)

RNG_SEED = 7316


def _rot_rpy(r, p, y):
    """R = Rz(y) Ry(p) Rx(r), written out (the roll-pitch-yaw convention)."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), \
        math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _eval(s, wl, wr):
    c = s.CreateDefaultContext()
    s.get_wrench_left_input_port().FixValue(c, wl)
    s.get_wrench_right_input_port().FixValue(c, wr)
    return (
        s.get_tau_output_port().Eval(c),
        s.get_f_z_output_port().Eval(c),
        s.get_p_cop_output_port().Eval(c),
    )


def test_ports():
    s = FootForceTorqueResultant()
    assert [(p.get_name(), p.size()) for p in (s.get_input_port(0), s.get_input_port(1))] == [
        ("wrench_left", 6),
        ("wrench_right", 6),
    ]
    assert [(s.get_output_port(i).get_name(), s.get_output_port(i).size()) for i in range(3)] == [
        ("tau", 2),
        ("f_z", 1),
        ("p_cop", 2),
    ]
    assert s.num_discrete_state_groups() == 0 and s.num_continuous_states() == 0
    assert s.HasDirectFeedthrough(0, 0) and s.HasDirectFeedthrough(1, 2)
    assert s.get_p_cop_output_port().get_index() == 2


def test_random_wrenches_and_poses_against_r_cross_f_sums():
    """500 random wrenches on random sensor poses: tau = sum(R tau_S + p x R f_S)[x, y]."""
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(50):
        p_l, p_r = rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.2, 0.2, 3)
        rpy_l, rpy_r = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3)
        s = FootForceTorqueResultant(
            FootForceTorqueParams(p_BSl=p_l, p_BSr=p_r, rpy_BSl=rpy_l, rpy_BSr=rpy_r)
        )
        R_l, R_r = _rot_rpy(*rpy_l), _rot_rpy(*rpy_r)
        c = s.CreateDefaultContext()
        for _ in range(10):
            wl = np.concatenate([rng.normal(0, 5, 3), rng.normal([0, 0, 150], [20, 20, 60])])
            wr = np.concatenate([rng.normal(0, 5, 3), rng.normal([0, 0, 150], [20, 20, 60])])
            s.get_wrench_left_input_port().FixValue(c, wl)
            s.get_wrench_right_input_port().FixValue(c, wr)
            f_l, f_r = R_l @ wl[3:], R_r @ wr[3:]
            tau = R_l @ wl[:3] + R_r @ wr[:3] + np.cross(p_l, f_l) + np.cross(p_r, f_r)
            f_z = f_l[2] + f_r[2]
            np.testing.assert_allclose(s.get_tau_output_port().Eval(c), tau[:2], atol=1e-11)
            np.testing.assert_allclose(s.get_f_z_output_port().Eval(c), [f_z], atol=1e-11)
            if f_z > 1.0:
                np.testing.assert_allclose(
                    s.get_p_cop_output_port().Eval(c), [-tau[1] / f_z, tau[0] / f_z], atol=1e-12
                )


def _sensor_wrench_of_point_forces(points_B, forces_B, p_BS, R_BS):
    """Wrench [torque; force] at the sensor origin, in S, of point forces below the sensor."""
    tau_B = sum(np.cross(c - p_BS, f) for c, f in zip(points_B, forces_B, strict=True))
    f_B = sum(forces_B)
    return np.concatenate([R_BS.T @ tau_B, R_BS.T @ f_B])


def test_cop_of_ground_forces_on_the_sole_plane():
    """Point contact forces on the sole plane (z_B = 0), with horizontal components: the COP is
    their normal-force-weighted mean point, with the design.md sensor poses."""
    rng = np.random.default_rng(RNG_SEED + 1)
    s = FootForceTorqueResultant()
    p_l, p_r = np.array([0, 0.0726, 0.025]), np.array([0, -0.0726, 0.025])
    for _ in range(300):
        n_l, n_r = rng.integers(1, 5, size=2)
        lo_l, hi_l = [-0.06, 0.0226], [0.13, 0.1226]  # left sole, in B [m]
        lo_r, hi_r = [-0.06, -0.1226], [0.13, -0.0226]
        pts_l = [np.array([*rng.uniform(lo_l, hi_l), 0.0]) for _ in range(n_l)]
        pts_r = [np.array([*rng.uniform(lo_r, hi_r), 0.0]) for _ in range(n_r)]
        f_l = [np.array([*rng.normal(0, 10, 2), rng.uniform(5, 80)]) for _ in range(n_l)]
        f_r = [np.array([*rng.normal(0, 10, 2), rng.uniform(5, 80)]) for _ in range(n_r)]
        wl = _sensor_wrench_of_point_forces(pts_l, f_l, p_l, np.eye(3))
        wr = _sensor_wrench_of_point_forces(pts_r, f_r, p_r, np.eye(3))
        tau, f_z, p_cop = _eval(s, wl, wr)
        fz_all = np.array([f[2] for f in f_l + f_r])
        cop = sum(fz * c[:2] for fz, c in zip(fz_all, pts_l + pts_r, strict=True)) / fz_all.sum()
        np.testing.assert_allclose(f_z, [fz_all.sum()], rtol=1e-12)
        np.testing.assert_allclose(p_cop, cop, atol=1e-12)
    # Signs of design.md: COP ahead of the origin -> tau_y < 0; to the left -> tau_x > 0.
    wl = _sensor_wrench_of_point_forces(
        [np.array([0.05, 0.09, 0.0])], [np.array([0.0, 0.0, 100.0])], p_l, np.eye(3)
    )
    tau, _, _ = _eval(s, wl, np.zeros(6))
    assert tau[1] < 0 and tau[0] > 0


def test_low_normal_force_is_floored():
    """Below f_z_min the COP divides by f_z_min: finite, continuous, shrinking with the moment."""
    s = FootForceTorqueResultant(FootForceTorqueParams(f_z_min=2.0))
    wl = np.array([0.1, -0.2, 0.0, 0.0, 0.0, 0.5])
    wr = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
    tau, f_z, p_cop = _eval(s, wl, wr)
    assert f_z[0] == pytest.approx(0.8)
    # by hand, the default sensors at (0, +-0.0726, 0.025) m: tau_x = 0.1 + 0.0726 (0.5 - 0.3),
    # tau_y = -0.2; the COP divides by the floor, 2 N, not by 0.8
    np.testing.assert_allclose(tau, [0.1 + 0.0726 * 0.2, -0.2], atol=1e-12)
    np.testing.assert_allclose(p_cop, [0.1, (0.1 + 0.0726 * 0.2) / 2.0], atol=1e-12)
    # shrinking with the moment: the left sensor's torques halved, the COP moves by half of
    # their share (the forces' moment, 0.0726 * 0.2 N m, unchanged)
    _, _, p_half = _eval(s, wl * [0.5, 0.5, 0.5, 1, 1, 1], wr)
    np.testing.assert_allclose(p_half, [0.05, (0.05 + 0.0726 * 0.2) / 2.0], atol=1e-12)
    # continuous through the floor: a total f_z just below and just above 2 N
    just = [_eval(s, np.array([0.1, -0.2, 0, 0, 0, 1.0 + d]), np.array([0, 0, 0, 0, 0, 1.0]))[2]
            for d in (-1e-9, 1e-9)]
    np.testing.assert_allclose(just[0], just[1], atol=1e-9)
    _, _, p_cop = _eval(s, np.zeros(6), np.array([0, 0, 0, 0, 0, -50.0]))  # pulling
    assert np.all(np.isfinite(p_cop))


def test_scalar_conversion():
    s = FootForceTorqueResultant()
    ad = s.ToAutoDiffXd()
    assert ad is not None and s.ToSymbolicMaybe() is not None
    c = ad.CreateDefaultContext()
    wl, wr = np.array([1, 2, 3, 4, 5, 160.0]), np.array([-1, 0, 2, 3, -5, 140.0])
    ad.get_input_port(0).FixValue(c, wl)
    ad.get_input_port(1).FixValue(c, wr)
    got = [v.value() for v in ad.get_output_port(2).Eval(c)]
    np.testing.assert_allclose(got, _eval(s, wl, wr)[2], rtol=1e-14)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(f_z_min=0.0), "f_z_min"),
        (dict(f_z_min=-1.0), "f_z_min"),
        (dict(p_BSl=(0.0, 0.1)), "p_BSl"),
        (dict(rpy_BSr=(0.0, float("nan"), 0.0)), "rpy_BSr"),
    ],
)
def test_bad_parameters(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FootForceTorqueParams(**kwargs)


def test_yaml():
    p = load_params(FootForceTorqueParams, data="p_BSl: [0.01, 0.08, 0.03]\nf_z_min: 5.0\n")
    assert p.p_BSl == (0.01, 0.08, 0.03) and p.f_z_min == 5.0 and p.p_BSr == (0, -0.0726, 0.025)


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_cop_on_static_tilted_robot_matches_simulator_contact_cop(axis):
    """On a board held at 10 deg, the block's COP (from the F/T sensors) equals the simulator's
    contact COP within 5 mm (issue acceptance). The contact COP is computed here from the plant's
    contact results: the moment of the contact forces on the feet about B's origin."""
    import math

    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from slopebal_drake.robot import model
    from slopebal_drake.robot.board import BoardProfile
    from slopebal_drake.robot.plant import PlantConfig, add_posture_hold, build_robot_on_board
    from slopebal_drake.sensors import add_sensors

    tilt = math.radians(10.0)
    roll, pitch = (tilt, 0.0) if axis == "roll" else (0.0, tilt)
    builder = DiagramBuilder()
    config = PlantConfig(board_profile=BoardProfile.static(roll, pitch),
                         posture=model.upright_stance_posture(roll, pitch))
    h = build_robot_on_board(builder, config)
    add_posture_hold(builder, h)
    sensors = add_sensors(builder, h)
    block = builder.AddSystem(FootForceTorqueResultant())
    builder.Connect(sensors.ft.GetOutputPort("wrench_left"), block.GetInputPort("wrench_left"))
    builder.Connect(sensors.ft.GetOutputPort("wrench_right"), block.GetInputPort("wrench_right"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(0.5)
    root = sim.get_context()
    plant = h.plant
    pc = plant.GetMyContextFromRoot(root)
    p_cop = block.GetOutputPort("p_cop").Eval(block.GetMyContextFromRoot(root))

    # B from the actual foot poses; contact forces on the feet from the contact results.
    feet = [plant.GetBodyByName(n, h.robot) for n in model.FOOT_BODIES]
    X_WB = model.base_frame_from_feet(*[plant.EvalBodyPoseInWorld(pc, b) for b in feet])
    R_BW = X_WB.rotation().inverse().matrix()
    results = plant.get_contact_results_output_port().Eval(pc)
    foot_index = {b.index() for b in feet}
    f_B, m_B = np.zeros(3), np.zeros(3)
    for k in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(k)
        f_W = info.contact_force()  # on body B of the pair, at the contact point
        if info.bodyB_index() in foot_index:
            f = f_W
        elif info.bodyA_index() in foot_index:
            f = -f_W
        else:
            continue
        r_B = R_BW @ (info.contact_point() - X_WB.translation())
        f_b = R_BW @ f
        f_B += f_b
        m_B += np.cross(r_B, f_b)
    expected = np.array([-m_B[1] / f_B[2], m_B[0] / f_B[2]])
    assert f_B[2] > 250.0
    assert np.linalg.norm(p_cop - expected) < 5e-3

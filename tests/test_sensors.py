"""Sensors on a static tilted board: F/T sign and frames, COP, IMU, encoders, truth, noise."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from slopebal_drake.paths import models_dir
from slopebal_drake.robot import model
from slopebal_drake.robot.board import BoardProfile
from slopebal_drake.robot.plant import PlantConfig, add_posture_hold, build_robot_on_board
from slopebal_drake.sensors import (
    Encoders,
    ForceTorqueSensor,
    NoiseStream,
    SensorNoise,
    add_sensors,
)

G = 9.81
TILT = math.radians(10.0)
P_BS = {"l": np.array([0.0, 0.0726, 0.025]), "r": np.array([0.0, -0.0726, 0.025])}  # design.md
SIDE = {"l": "left", "r": "right"}


def _weight_above_sensors() -> float:
    root = ET.parse(models_dir() / "coman_like.urdf").getroot()
    m = {k.get("name"): float(k.find("inertial/mass").get("value")) for k in root.findall("link")}
    return G * (sum(m.values()) - m["l_foot"] - m["r_foot"])


class Tilted:
    """The SEA robot standing still on a board held at a constant tilt, after 0.5 s."""

    def __init__(self, roll, pitch, contact):
        self.alpha = np.array([roll, pitch])
        builder = DiagramBuilder()
        self.h = build_robot_on_board(
            builder, PlantConfig(contact=contact, board_profile=BoardProfile.static(roll, pitch))
        )
        add_posture_hold(builder, self.h)
        self.s = add_sensors(builder, self.h)
        self.diagram = builder.Build()
        self.sim = Simulator(self.diagram)
        self.sim.AdvanceTo(0.5)
        root = self.sim.get_context()
        self.plant = self.h.plant
        self.pc = self.plant.GetMyContextFromRoot(root)
        self.ctx = {
            name: sys.GetMyContextFromRoot(root)
            for name, sys in (
                ("ft", self.s.ft),
                ("imu", self.s.imu),
                ("enc", self.s.encoders),
                ("gt", self.s.ground_truth),
            )
        }

    def out(self, system, port):
        sys = getattr(
            self.s, {"ft": "ft", "imu": "imu", "enc": "encoders", "gt": "ground_truth"}[system]
        )
        return sys.GetOutputPort(port).Eval(self.ctx[system])

    def pose(self, body):
        return self.plant.GetBodyByName(body, self.h.robot).EvalPoseInWorld(self.pc)

    def contact_cop_in_sensor_base(self):
        """Contact COP (from the point-pair results) in B built from the two sensor frames."""
        R_WB, p_WB = self.sensor_base()
        results = self.plant.get_contact_results_output_port().Eval(self.pc)
        feet = {int(self.plant.GetBodyByName(f"{s}_foot").index()) for s in "lr"}
        f, tau = np.zeros(3), np.zeros(3)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            fi = info.contact_force()  # on body B of the pair
            if int(info.bodyA_index()) in feet:
                fi = -fi
            elif int(info.bodyB_index()) not in feet:
                continue
            f += fi
            tau += np.cross(info.contact_point() - p_WB, fi)
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            F = info.F_Ac_W()  # on the body of geometry M: the foot pad (compliant) or board
            body_M = self.plant.GetBodyFromFrameId(
                self.h.scene_graph.model_inspector().GetFrameId(info.contact_surface().id_M())
            )
            sign = 1.0 if int(body_M.index()) in feet else -1.0
            fi = sign * F.translational()
            f += fi
            tau += sign * F.rotational() + np.cross(info.contact_surface().centroid() - p_WB, fi)
        f_B, tau_B = R_WB.T @ f, R_WB.T @ tau
        return np.array([-tau_B[1] / f_B[2], tau_B[0] / f_B[2]])

    def sensor_base(self):
        """B from the sensor frames: R_WB = R_WS, origin 0.025 m below the sensors' midpoint."""
        Xl, Xr = self.pose("l_ft_sensor"), self.pose("r_ft_sensor")
        R = Xl.rotation().matrix()
        p = 0.5 * (Xl.translation() + Xr.translation()) - 0.025 * R[:, 2]
        return R, p


@pytest.fixture(
    scope="module",
    params=[("pitch", "point"), ("roll", "point"), ("pitch", "hydroelastic")],
    ids=lambda p: f"{p[0]}-{p[1]}",
)
def tilted(request):
    axis, contact = request.param
    return Tilted(TILT if axis == "roll" else 0.0, TILT if axis == "pitch" else 0.0, contact)


def test_ft_wrenches_in_world_sum_to_weight_vector(tilted):
    weight = _weight_above_sensors()
    f_W = np.zeros(3)
    for s in "lr":
        w = tilted.out("ft", f"wrench_{SIDE[s]}")
        f_W += tilted.pose(f"{s}_ft_sensor").rotation().matrix() @ w[3:]
    assert np.linalg.norm(f_W - [0.0, 0.0, weight]) / weight < 0.01


def test_ft_cop_matches_contact_cop_within_5_mm(tilted):
    R_WB, p_WB = tilted.sensor_base()
    f_B, tau_B = np.zeros(3), np.zeros(3)
    for s in "lr":
        w = tilted.out("ft", f"wrench_{SIDE[s]}")
        R_BS = R_WB.T @ tilted.pose(f"{s}_ft_sensor").rotation().matrix()
        f, tau = R_BS @ w[3:], R_BS @ w[:3]
        f_B += f
        tau_B += tau + np.cross(P_BS[s], f)
    cop_ft = np.array([-tau_B[1] / f_B[2], tau_B[0] / f_B[2]])
    cop_contact = tilted.contact_cop_in_sensor_base()
    assert np.linalg.norm(cop_ft - cop_contact) < 5e-3
    # The ground truth's COP is the same contact COP.
    np.testing.assert_allclose(tilted.out("gt", "cop_B"), cop_contact, atol=2e-4)
    # The robot stands on the inside of the polygon.
    assert -0.06 < cop_ft[0] < 0.13 and abs(cop_ft[1]) < 0.123


def test_sensor_frames_at_design_offsets_in_true_base_frame(tilted):
    X_WB = tilted.out("gt", "X_WB")
    for s in "lr":
        X_BS = X_WB.InvertAndCompose(tilted.pose(f"{s}_ft_sensor"))
        np.testing.assert_allclose(X_BS.translation(), P_BS[s], atol=5e-4)
        np.testing.assert_allclose(X_BS.rotation().matrix(), np.eye(3), atol=2e-3)


def test_ground_truth_board_angles_and_inclination(tilted):
    np.testing.assert_allclose(tilted.out("gt", "board_angles"), tilted.alpha, atol=1e-3)
    # eq. (19) on B's z axis: alpha_x = atan2(-k_y, k_z), alpha_y = atan2(k_x, k_z).
    R_WB, _ = tilted.sensor_base()
    k = R_WB[:, 2]
    expected = [math.atan2(-k[1], k[2]), math.atan2(k[0], k[2])]
    np.testing.assert_allclose(tilted.out("gt", "alpha"), expected, atol=2e-3)
    np.testing.assert_allclose(tilted.out("gt", "alpha"), tilted.alpha, atol=math.radians(0.5))


def test_ground_truth_com_and_pelvis(tilted):
    com_W = tilted.plant.CalcCenterOfMassPositionInWorld(tilted.pc, [tilted.h.robot])
    np.testing.assert_allclose(tilted.out("gt", "com_W"), com_W, atol=1e-9)
    X_WB = tilted.out("gt", "X_WB")
    np.testing.assert_allclose(tilted.out("gt", "com_B"), X_WB.inverse().multiply(com_W), atol=1e-9)
    X_WP = tilted.pose("pelvis")
    assert tilted.out("gt", "pelvis_height")[0] == pytest.approx(X_WP.translation()[2])
    tilt = math.acos(X_WP.rotation().matrix()[2, 2])
    assert tilted.out("gt", "pelvis_tilt")[0] == pytest.approx(tilt, abs=1e-9)


def test_imu_reports_pelvis_orientation_and_world_angular_velocity(tilted):
    X_WI = tilted.pose("imu")
    q = tilted.out("imu", "orientation")
    q_true = X_WI.rotation().ToQuaternion().wxyz()
    assert min(np.linalg.norm(q - q_true), np.linalg.norm(q + q_true)) < 1e-9
    V = tilted.plant.GetBodyByName("imu").EvalSpatialVelocityInWorld(tilted.pc)
    np.testing.assert_allclose(tilted.out("imu", "angular_velocity"), V.rotational(), atol=1e-9)


def test_encoders_report_link_side_angles(tilted):
    plant, pc = tilted.plant, tilted.pc
    q, v = tilted.out("enc", "q"), tilted.out("enc", "v")
    for i, name in enumerate(model.JOINT_NAMES):
        j = plant.GetJointByName(name)
        expected_q, expected_v = j.GetOnePosition(pc), j.GetOneVelocity(pc)
        if plant.HasJointNamed(name + "_motor"):
            jm = plant.GetJointByName(name + "_motor")
            expected_q += jm.GetOnePosition(pc)
            expected_v += jm.GetOneVelocity(pc)
        assert q[i] == pytest.approx(expected_q, abs=1e-12)
        assert v[i] == pytest.approx(expected_v, abs=1e-12)
    # Holding the (upright) posture: link side within 2 deg of it.
    assert np.degrees(np.max(np.abs(q - tilted.h.posture))) < 2.0


# ---------------------------------------------------------------------------------------------
# Noise and bias options.
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def bare_plant():
    plant = MultibodyPlant(0.0)
    robot = model.add_robot(plant, "series_elastic")
    plant.Finalize()
    return plant, robot


def _ft_samples(plant, robot, noise, times):
    ft = ForceTorqueSensor(plant, robot, noise)
    ctx = ft.CreateDefaultContext()
    forces = [SpatialForce(np.zeros(3), np.zeros(3)) for _ in range(plant.num_joints())]
    j = plant.GetJointByName("l_ft_joint").index()
    forces[j] = SpatialForce(np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, -150.0]))
    ft.get_reaction_forces_input_port().FixValue(ctx, forces)
    out = []
    for t in times:
        ctx.SetTime(t)
        out.append(ft.GetOutputPort("wrench_left").Eval(ctx).copy())
    return np.array(out)


def test_ft_default_is_negated_reaction_without_noise(bare_plant):
    w = _ft_samples(*bare_plant, None, [0.0, 0.5, 1.234])
    np.testing.assert_array_equal(w, np.tile([-0.1, -0.2, -0.3, -1.0, -2.0, 150.0], (3, 1)))


def test_ft_noise_is_seeded_with_given_std_and_bias(bare_plant):
    std = (0.01, 0.01, 0.01, 2.0, 2.0, 3.0)
    bias = (0.0, 0.0, 0.5, 0.0, -1.0, 4.0)
    times = np.arange(20000) * 1e-3
    a = _ft_samples(*bare_plant, SensorNoise(std=std, bias=bias, seed=5), times)
    b = _ft_samples(*bare_plant, SensorNoise(std=std, bias=bias, seed=5), times[::-1])[::-1]
    c = _ft_samples(*bare_plant, SensorNoise(std=std, bias=bias, seed=6), times[:100])
    np.testing.assert_array_equal(a, b)  # a function of (seed, time), not of call order
    assert not np.allclose(a[:100], c)
    clean = np.array([-0.1, -0.2, -0.3, -1.0, -2.0, 150.0])
    tol = 4.0 * np.array(std) / math.sqrt(len(times))  # 4 sigma of the sample mean
    assert np.all(np.abs(a.mean(axis=0) - (clean + bias)) < tol)
    np.testing.assert_allclose(a.std(axis=0), std, rtol=0.03)


@pytest.mark.parametrize("kwargs, field", [
    (dict(period=0.0), "period"),  # was a ZeroDivisionError at the first sample
    (dict(period=math.inf), "period"),
    (dict(std=math.nan), "std"),  # was every reading NaN
    (dict(std=(0.1, -0.1)), "std"),
    (dict(bias=(0.0, math.inf)), "bias"),
    (dict(std="0.1"), "std"),
    (dict(seed=-1), "seed"),
    (dict(seed=1.5), "seed"),
])
def test_noise_rejects_bad_options_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"^SensorNoise\.{field} ") as info:
        SensorNoise(**kwargs)
    assert "\n" not in str(info.value)


def test_a_noise_vector_of_the_wrong_length_for_its_sensor_is_refused():
    noise = SensorNoise(std=(0.1, 0.1, 0.1))  # 3 values for a 6-component wrench
    with pytest.raises(ValueError, match=r"SensorNoise\.std must be one number or 6 .* got 3"):
        NoiseStream(noise, 6)
    assert NoiseStream(SensorNoise(std=0.1), 6).sample(0.0).shape == (6,)  # a scalar broadcasts


def test_deflection_noise_is_seeded_on_the_springs_only_and_leaves_q_alone(bare_plant):
    plant, robot = bare_plant
    ctx = plant.CreateDefaultContext()
    sea = np.array([plant.HasJointNamed(n + "_motor", robot) for n in model.JOINT_NAMES])
    q = np.linspace(-0.2, 0.2, model.NUM_JOINTS)
    deflection = np.where(sea, np.linspace(0.01, 0.03, model.NUM_JOINTS), 0.0)
    model.set_joint_posture(plant, ctx, robot, q, deflection)
    x = plant.GetPositionsAndVelocities(ctx, robot)
    std, times = 2e-3, np.arange(5000) * 1e-3

    def samples(noise, port):
        enc = Encoders(plant, robot, deflection_noise=noise)
        ectx = enc.CreateDefaultContext()
        enc.get_robot_state_input_port().FixValue(ectx, x)
        out = []
        for t in times:
            ectx.SetTime(t)
            out.append(enc.GetOutputPort(port).Eval(ectx).copy())
        return np.array(out)

    d = samples(SensorNoise(std=std, seed=3), "deflection")
    assert sea.sum() > 0 and np.all(d[:, ~sea] == 0.0)  # a rigid joint has no spring to read
    tol = 4.0 * std / math.sqrt(len(times))  # 4 sigma of the sample mean
    assert np.all(np.abs(d[:, sea].mean(axis=0) - deflection[sea]) < tol)
    np.testing.assert_allclose(d[:, sea].std(axis=0), std, rtol=0.05)
    np.testing.assert_array_equal(d, samples(SensorNoise(std=std, seed=3), "deflection"))
    assert not np.allclose(d[:100], samples(SensorNoise(std=std, seed=4), "deflection")[:100])
    np.testing.assert_array_equal(samples(SensorNoise(std=std, seed=3), "q")[0], q)  # noise-free

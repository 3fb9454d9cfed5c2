"""The generated COMAN-like URDFs against the data sheet (numbers typed in here from it)."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex
from pydrake.systems.framework import DiagramBuilder

from slopebal_drake.paths import configure_parser, model_url, models_dir
from slopebal_drake.robot import model
from slopebal_drake.robot.urdf_writer import generate_urdf

FILES = {"series_elastic": "coman_like.urdf", "rigid": "coman_like_rigid.urdf"}

# Data sheet §2: (name, axis, lower, upper) in COMAN's order; left roll limits mirrored.
DATASHEET_JOINTS = [
    ("l_hip_pitch", (0, 1, 0), -1.9199, 0.7854),
    ("l_hip_roll", (1, 0, 0), -0.4363, 1.0472),
    ("l_hip_yaw", (0, 0, 1), -0.8727, 0.8727),
    ("l_knee", (0, 1, 0), -0.1745, 1.9199),
    ("l_ankle_roll", (1, 0, 0), -0.6109, 0.6109),
    ("l_ankle_pitch", (0, 1, 0), -1.2217, 1.2217),
    ("r_hip_pitch", (0, 1, 0), -1.9199, 0.7854),
    ("r_hip_roll", (1, 0, 0), -1.0472, 0.4363),
    ("r_hip_yaw", (0, 0, 1), -0.8727, 0.8727),
    ("r_knee", (0, 1, 0), -0.1745, 1.9199),
    ("r_ankle_roll", (1, 0, 0), -0.6109, 0.6109),
    ("r_ankle_pitch", (0, 1, 0), -1.2217, 1.2217),
    ("waist_roll", (0.93969, 0, 0.34202), -0.5236, 0.5235),
    ("waist_pitch", (0, 1, 0), -0.3491, 0.8727),
    ("waist_yaw", (0, 0, 1), -1.3963, 1.3963),
    ("l_shoulder_pitch", (0, 1, 0), -3.4034, 1.6581),
    ("l_shoulder_roll", (1, 0, 0), -0.31415, 2.094),
    ("l_shoulder_yaw", (0, 0, 1), -1.5708, 1.5708),
    ("l_elbow", (0, 1, 0), -2.3562, 0.0),
    ("r_shoulder_pitch", (0, 1, 0), -3.4034, 1.6581),
    ("r_shoulder_roll", (1, 0, 0), -2.094, 0.31415),
    ("r_shoulder_yaw", (0, 0, 1), -1.5708, 1.5708),
    ("r_elbow", (0, 1, 0), -2.3562, 0.0),
]
SEA_K = {  # data sheet §6 / §9 [N m/rad]
    **{f"{s}_{j}": 395.46 for s in "lr" for j in ("hip_pitch", "knee", "ankle_pitch")},
    "waist_pitch": 395.46,
    "waist_yaw": 395.46,
    **{f"{s}_{j}": 120.0 for s in "lr" for j in ("shoulder_pitch", "shoulder_roll", "elbow")},
}
REFLECTED_INERTIA = (5.4e-6 + 8.47e-6) * 100**2  # [kg m^2], data sheet §6


def _load(variant, with_scene_graph=True):
    plant = MultibodyPlant(1e-3)
    if with_scene_graph:
        from pydrake.geometry import SceneGraph

        scene_graph = SceneGraph()
        plant.RegisterAsSourceForSceneGraph(scene_graph)
        plant._test_keep_alive = scene_graph  # the plant does not own it
    parser = Parser(plant)
    configure_parser(parser)
    (instance,) = parser.AddModels(url=model_url(FILES[variant]))
    plant.Finalize()
    return plant, instance


@pytest.fixture(scope="module", params=list(FILES))
def loaded(request):
    plant, instance = _load(request.param)
    return request.param, plant, instance


@pytest.mark.parametrize("variant", list(FILES))
def test_committed_urdf_equals_generator_output(variant):
    """The committed files are exactly what urdf_writer generates (regenerate and commit)."""
    assert (models_dir() / FILES[variant]).read_text() == generate_urdf(variant)


def test_urdf_is_well_formed_xml_without_copied_meshes():
    """Plain primitives only: no mesh references to files we do not ship."""
    for name in FILES.values():
        root = ET.parse(models_dir() / name).getroot()
        assert root.tag == "robot"
        assert not root.findall(".//mesh")


def test_total_mass_in_range(loaded):
    _, plant, _ = loaded
    mass = plant.CalcTotalMass(plant.CreateDefaultContext())
    assert 30.5 <= mass <= 32.5


def test_com_height_above_soles_in_zero_pose(loaded):
    """Data sheet §1: COM about 0.535 m above the soles with all joints at zero."""
    _, plant, instance = loaded
    ctx = plant.CreateDefaultContext()
    com = plant.CalcCenterOfMassPositionInWorld(ctx)
    # Sole = foot (F/T) frame origin 0.025 m down (sensor 0.065, sole 0.09 below the ankle).
    sole_z = plant.GetBodyByName("l_foot", instance).EvalPoseInWorld(ctx).translation()[2] - 0.025
    assert com[2] - sole_z == pytest.approx(0.535, abs=0.01)


def test_23_link_side_joints_in_order_with_datasheet_axes_and_limits():
    """Rigid model: the 23 joints themselves; SEA model: limits on the motor joints."""
    rigid, ri = _load("rigid", with_scene_graph=False)
    sea, si = _load("series_elastic", with_scene_graph=False)
    assert list(model.JOINT_NAMES) == [j[0] for j in DATASHEET_JOINTS]
    for name, axis, lo, hi in DATASHEET_JOINTS:
        axis = np.array(axis) / np.linalg.norm(axis)
        j = rigid.GetJointByName(name, ri)
        np.testing.assert_allclose(j.revolute_axis(), axis, atol=1e-5)
        assert (j.position_lower_limits()[0], j.position_upper_limits()[0]) == pytest.approx(
            (lo, hi), abs=1e-6
        )
        limited = (
            sea.GetJointByName(name + "_motor", si)
            if name in SEA_K
            else sea.GetJointByName(name, si)
        )
        np.testing.assert_allclose(limited.revolute_axis(), axis, atol=1e-5)
        assert limited.position_lower_limits()[0] == pytest.approx(lo, abs=1e-6)
        assert limited.position_upper_limits()[0] == pytest.approx(hi, abs=1e-6)
    # Joint positions in the generalized coordinates follow COMAN's order too (rigid model).
    starts = [rigid.GetJointByName(n, ri).position_start() for n in model.JOINT_NAMES]
    assert sorted(starts) == starts


@pytest.mark.parametrize("variant", list(FILES))
def test_actuators_23_link_side_plus_motor_sides(variant):
    plant, instance = _load(variant, with_scene_graph=False)
    assert plant.num_actuators() == 23
    driven = [plant.get_joint_actuator(JointActuatorIndex(i)).joint().name() for i in range(23)]
    if variant == "rigid":
        assert sorted(driven) == sorted(n for n, *_ in DATASHEET_JOINTS)
        assert plant.num_positions() == 7 + 23
    else:
        expected = [n + "_motor" if n in SEA_K else n for n, *_ in DATASHEET_JOINTS]
        assert sorted(driven) == sorted(expected)
        # 14 passive link-side spring joints in addition: nq = 7 + 23 + 14.
        assert plant.num_positions() == 7 + 23 + len(SEA_K)
        for name in SEA_K:
            assert plant.GetJointByName(name, instance).num_positions() == 1
    # Actuators are named after the link-side joint they drive.
    names = [plant.get_joint_actuator(JointActuatorIndex(i)).name() for i in range(23)]
    assert [d.removesuffix("_motor") for d in driven] == names


def test_reflected_rotor_inertia_and_pd_gains():
    plant, _ = _load("series_elastic", with_scene_graph=False)
    for i in range(plant.num_actuators()):
        a = plant.get_joint_actuator(JointActuatorIndex(i))
        reflected = a.default_rotor_inertia() * a.default_gear_ratio() ** 2
        assert reflected == pytest.approx(REFLECTED_INERTIA, rel=1e-9)
        assert a.has_controller() and a.get_controller_gains().p > 0


def _spring_stiffness(plant) -> dict:
    """Default stiffness of every RevoluteSpring of a finalized plant, keyed by joint name."""
    from pydrake.multibody.tree import ForceElementIndex, RevoluteSpring

    springs = {}
    for i in range(plant.num_force_elements()):
        fe = plant.get_force_element(ForceElementIndex(i))
        if isinstance(fe, RevoluteSpring):
            springs[plant.get_joint(fe.joint().index()).name()] = fe.default_stiffness()
    return springs


def test_springs_added_with_datasheet_stiffness_and_damping():
    plant = MultibodyPlant(1e-3)
    instance = model.add_robot(plant, "series_elastic")
    plant.Finalize()
    springs = _spring_stiffness(plant)
    assert springs == pytest.approx(SEA_K, abs=0.01)
    for name in SEA_K:
        assert plant.GetJointByName(name, instance).default_damping() == pytest.approx(0.2)


def test_spring_scale_multiplies_each_groups_stiffness():
    """SpringScale(legs, waist, arms) multiplies the data sheet's springs group by group."""
    plant = MultibodyPlant(1e-3)
    instance = model.add_robot(plant, "series_elastic", add_springs=False)
    model.add_series_elastic_springs(plant, instance, model.SpringScale(legs=2, waist=3, arms=0.5))
    plant.Finalize()
    springs = _spring_stiffness(plant)
    factor = {"hip_pitch": 2, "knee": 2, "ankle_pitch": 2, "waist_pitch": 3, "waist_yaw": 3,
              "shoulder_pitch": 0.5, "shoulder_roll": 0.5, "elbow": 0.5}
    expected = {n: k * factor[n.removeprefix("l_").removeprefix("r_")] for n, k in SEA_K.items()}
    assert springs == pytest.approx(expected, abs=0.01)


@pytest.mark.parametrize("group, value", [("legs", 0.0), ("waist", -1.0), ("arms", 25.0)])
def test_spring_scale_out_of_range_names_the_group_and_the_range(group, value):
    with pytest.raises(ValueError, match=rf"spring_scale\.{group} must be in \(0, 20\]"):
        model.SpringScale(**{group: value})


def test_ft_sensor_links_0065_below_ankle_and_imu_on_pelvis():
    plant, instance = _load("rigid", with_scene_graph=False)
    ctx = plant.CreateDefaultContext()
    for s in "lr":
        X_AS = plant.CalcRelativeTransform(
            ctx, plant.GetFrameByName(f"{s}_ankle"), plant.GetFrameByName(f"{s}_ft_sensor")
        )
        np.testing.assert_allclose(X_AS.translation(), [0, 0, -0.065], atol=1e-9)
        np.testing.assert_allclose(X_AS.rotation().matrix(), np.eye(3), atol=1e-12)
        ft = plant.GetJointByName(f"{s}_ft_joint")
        assert ft.type_name() == "weld"
        assert ft.parent_body().name() == f"{s}_ft_sensor" and ft.child_body().name() == f"{s}_foot"
    X_PI = plant.CalcRelativeTransform(
        ctx, plant.GetFrameByName("pelvis"), plant.GetFrameByName("imu")
    )
    np.testing.assert_allclose(X_PI.rotation().matrix(), np.eye(3), atol=1e-12)
    assert plant.GetBodyByName("pelvis").is_floating_base_body()


@pytest.fixture(scope="module")
def nominal_stance():
    """Rigid plant with a SceneGraph at the nominal posture, B at the world origin."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph

    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 1e-3)
    instance = model.add_robot(plant, "rigid")
    plant.Finalize()
    diagram = builder.Build()
    ctx = plant.GetMyMutableContextFromRoot(diagram.CreateDefaultContext())
    model.set_joint_posture(plant, ctx, instance, model.nominal_posture_vector())
    plant.SetFreeBodyPose(
        ctx,
        plant.GetBodyByName("pelvis"),
        model.pelvis_pose_for_stance(plant, ctx, instance, RigidTransform()),
    )
    return plant, sg, instance, ctx


def test_support_polygon_corners_in_base_frame(nominal_stance):
    """Sole-corner contact points and pad corners span x [-0.06, 0.13], y [-0.123, 0.123]."""
    plant, sg, instance, ctx = nominal_stance
    inspector = sg.model_inspector()
    points, pad_corners = [], []
    for s in "lr":
        body = plant.GetBodyByName(f"{s}_foot", instance)
        X_WF = body.EvalPoseInWorld(ctx)
        for gid in plant.GetCollisionGeometriesForBody(body):
            X_FG = inspector.GetPoseInFrame(gid)
            shape = inspector.GetShape(gid)
            name = inspector.GetName(gid)
            if "sole_corner" in name:
                r = shape.radius()
                points.append(X_WF.multiply(X_FG.translation() - [0, 0, r]))
            elif "foot_pad" in name:
                for sx in (-1, 1):
                    for sy in (-1, 1):
                        p = [sx * shape.width() / 2, sy * shape.depth() / 2, -shape.height() / 2]
                        pad_corners.append(X_WF.multiply(X_FG.multiply(p)))
    for pts in (np.array(points), np.array(pad_corners)):
        assert len(pts) == 8
        assert pts[:, 0].min() == pytest.approx(-0.06, abs=0.002)
        assert pts[:, 0].max() == pytest.approx(0.13, abs=0.002)
        assert pts[:, 1].min() == pytest.approx(-0.123, abs=0.002)
        assert pts[:, 1].max() == pytest.approx(0.123, abs=0.002)
        np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-6)  # all on B's sole plane


def test_nominal_stance_feet_flat_and_sensors_at_design_offsets(nominal_stance):
    plant, _, instance, ctx = nominal_stance
    for s, y in (("l", 0.0726), ("r", -0.0726)):
        X_WS = plant.GetBodyByName(f"{s}_ft_sensor", instance).EvalPoseInWorld(ctx)
        np.testing.assert_allclose(X_WS.translation(), [0.0, y, 0.025], atol=1e-9)
        np.testing.assert_allclose(X_WS.rotation().matrix(), np.eye(3), atol=1e-9)
    q = model.nominal_posture()
    assert q["l_knee"] > 0.1 and q["r_knee"] > 0.1  # knees bent
    pelvis_R = plant.GetBodyByName("pelvis").EvalPoseInWorld(ctx).rotation().matrix()
    np.testing.assert_allclose(pelvis_R, np.eye(3), atol=1e-9)


def test_nominal_com_inside_polygon_with_margin(nominal_stance):
    plant, _, _, ctx = nominal_stance
    com = plant.CalcCenterOfMassPositionInWorld(ctx)
    assert -0.06 + 0.05 < com[0] < 0.13 - 0.05
    assert abs(com[1]) < 0.005


def test_desired_state_layout_follows_actuator_index_order():
    plant, instance = _load("series_elastic", with_scene_graph=False)
    q = np.arange(23, dtype=float)  # q[i] = index of the joint in JOINT_NAMES
    xd = model.desired_state_from_posture(plant, instance, q)
    for i in range(23):
        joint = plant.get_joint_actuator(JointActuatorIndex(i)).joint().name()
        assert xd[i] == list(model.JOINT_NAMES).index(joint.removesuffix("_motor"))
    np.testing.assert_array_equal(xd[23:], 0.0)


def test_link_side_map_sums_motor_and_spring_angles():
    plant = MultibodyPlant(0.0)
    instance = model.add_robot(plant, "series_elastic")
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(11)
    motor, spring = rng.uniform(-0.3, 0.3, 23), rng.uniform(-0.05, 0.05, 23)
    expected = np.zeros(23)
    for i, name in enumerate(model.JOINT_NAMES):
        if name in SEA_K:
            plant.GetJointByName(name + "_motor").set_angle(ctx, motor[i])
            plant.GetJointByName(name).set_angle(ctx, spring[i])
            expected[i] = motor[i] + spring[i]
        else:
            plant.GetJointByName(name).set_angle(ctx, motor[i])
            expected[i] = motor[i]
    link = model.LinkSideMap(plant, instance)
    np.testing.assert_allclose(link.joint_positions(plant.GetPositions(ctx, instance)), expected)


def test_controller_plant_is_rigid_and_continuous():
    plant, instance = model.make_controller_plant()
    assert plant.time_step() == 0.0
    assert plant.num_positions(instance) == 30
    assert not model.is_series_elastic(plant, instance)


def test_upright_stance_on_tilted_board_keeps_feet_flat_and_pelvis_level():
    roll, pitch = 0.0, math.radians(10.0)
    q = model.upright_stance_posture(roll, pitch)
    plant, instance = model.make_controller_plant()
    ctx = plant.CreateDefaultContext()
    model.set_joint_posture(plant, ctx, instance, q)
    R_W_feet = plant.GetBodyByName("l_foot").EvalPoseInWorld(ctx).rotation().matrix()
    R_W_pelvis = plant.GetBodyByName("pelvis").EvalPoseInWorld(ctx).rotation().matrix()
    # Foot orientation relative to the pelvis = a 10 deg pitch about y.
    c, s = math.cos(pitch), math.sin(pitch)
    np.testing.assert_allclose(
        R_W_pelvis.T @ R_W_feet, [[c, 0, s], [0, 1, 0], [-s, 0, c]], atol=1e-4
    )

"""The robot on the actuated board: profiles, standing stability, board tracking."""

import dataclasses
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from slopebal_drake.paths import models_dir
from slopebal_drake.robot.board import (
    AxisProfile,
    BoardProfile,
    Sinusoid,
    board_friction_for_contact,
    evaluate_profile,
)
from slopebal_drake.robot.plant import PlantConfig
from slopebal_drake.stand import StandConfig, simulate_stand

G = 9.81
RNG_SEED = 20240613


def _weight_above_sensors(urdf_name: str) -> float:
    """m g of every URDF link except the two sole plates below the F/T sensors [N]."""
    root = ET.parse(models_dir() / urdf_name).getroot()
    masses = {
        link.get("name"): float(link.find("inertial/mass").get("value"))
        for link in root.findall("link")
    }
    return G * (sum(masses.values()) - masses["l_foot"] - masses["r_foot"])


# ---------------------------------------------------------------------------------------------
# Board profiles (pure functions).
# ---------------------------------------------------------------------------------------------
def test_flat_profile_is_zero():
    for t in (0.0, 0.3, 5.0, 100.0):
        np.testing.assert_array_equal(evaluate_profile(BoardProfile.flat(), t), np.zeros(4))


def test_paper_profile_after_ramp_in_is_14_deg_peak_to_peak_at_2_8_s():
    p = BoardProfile.paper_experiment_ii(ramp_in=1.0)
    t = np.linspace(1.0, 1.0 + 2.8, 2801)
    pitch = np.array([evaluate_profile(p, ti)[1] for ti in t])
    expected = math.radians(-7.0) + math.radians(7.0) * np.cos(2 * math.pi * t / 2.8)
    np.testing.assert_allclose(pitch, expected, atol=1e-12)
    assert math.degrees(pitch.max() - pitch.min()) == pytest.approx(14.0, abs=1e-3)
    assert pitch.max() <= 1e-12  # leans the robot back: alpha_y from 0 to -14 deg
    assert evaluate_profile(p, 0.0)[1] == 0.0 and evaluate_profile(p, 0.0)[3] == 0.0


def test_profile_rate_is_derivative_of_angle():
    rng = np.random.default_rng(RNG_SEED)
    p = BoardProfile(
        roll=AxisProfile(offset=0.05, sinusoids=(Sinusoid(0.1, 2.0, 0.3), Sinusoid(0.02, 0.7))),
        pitch=AxisProfile(ramp_to=-0.2, ramp_rate=0.1),
        start=0.5,
        ramp_in=1.2,
    )
    h = 1e-6
    for t in rng.uniform(0.0, 6.0, 50):
        numeric = (evaluate_profile(p, t + h)[:2] - evaluate_profile(p, t - h)[:2]) / (2 * h)
        np.testing.assert_allclose(evaluate_profile(p, t)[2:], numeric, atol=1e-6)


def test_ramp_reaches_angle_at_rate_and_holds():
    angle, rate = math.radians(10.0), math.radians(5.0)
    p = BoardProfile.ramp("roll", angle, rate, ramp_in=0.5)
    t = np.linspace(0.0, 4.0, 4001)
    x = np.array([evaluate_profile(p, ti) for ti in t])
    assert np.max(np.abs(x[:, 2])) == pytest.approx(rate, rel=1e-9)
    assert x[-1, 0] == pytest.approx(angle, abs=1e-12) and x[-1, 2] == 0.0
    # Duration = angle / rate + the ramp-in of the corners; then constant.
    done = t[np.argmax(np.isclose(x[:, 0], angle, rtol=0.0, atol=1e-12))]
    assert done == pytest.approx(angle / rate + 0.5, abs=2e-3)
    assert np.all(np.diff(x[:, 0]) >= 0.0)
    np.testing.assert_array_equal(x[:, 1], 0.0)


@pytest.mark.parametrize("profile", [
    BoardProfile(pitch=AxisProfile(ramp_to=math.radians(18.0), ramp_rate=math.radians(4.0)),
                 start=1.0, ramp_in=1.4),  # a long ramp: one corner of 1.4 s after 4.5 s
    BoardProfile(roll=AxisProfile(ramp_to=-0.01, ramp_rate=0.1), start=0.3, ramp_in=1.0),
    BoardProfile(roll=AxisProfile(offset=0.05), pitch=AxisProfile(ramp_to=0.1, ramp_rate=0.5),
                 start=0.5, ramp_in=2.0),  # the offset's ramp-in ends last
])
def test_the_board_stands_still_from_where_its_profile_says(profile):
    """Sampled every 1 ms: the commanded angles change until ``still_from`` and not after."""
    t_still = profile.still_from()
    t = np.arange(0.0, t_still + 2.0, 1e-3)
    x = np.array([evaluate_profile(profile, ti) for ti in t])
    after = t >= t_still + 1e-9
    np.testing.assert_array_equal(x[after], np.broadcast_to(x[-1], x[after].shape))
    assert np.abs(x[-1, 2:]).max() == 0.0
    moving = np.flatnonzero(np.abs(x[:, 2:]).max(axis=1) > 0.0)
    assert t[moving[-1]] == pytest.approx(t_still, abs=1.5e-3)


def test_a_board_that_never_moves_or_never_stops_says_so():
    assert BoardProfile.flat().still_from() == -math.inf
    assert BoardProfile.paper_experiment_ii().still_from() == math.inf


def test_a_held_tilt_is_added_at_every_time_and_not_ramped_in():
    motion = BoardProfile.sinusoid("pitch", 0.03, 1.3, start=2.0, ramp_in=1.0)
    held = dataclasses.replace(motion, hold=(-0.02, 0.3))
    for t in (0.0, 1.9, 2.4, 3.7):
        np.testing.assert_allclose(evaluate_profile(held, t),
                                   evaluate_profile(motion, t) + [-0.02, 0.3, 0.0, 0.0],
                                   rtol=0, atol=1e-15)
    assert held.still_from() == math.inf
    assert BoardProfile(hold=(0.0, 0.3)).still_from() == -math.inf


def test_ramp_in_is_smooth_from_rest():
    p = BoardProfile.sinusoid("pitch", math.radians(5.0), 1.0, ramp_in=1.0)
    x = np.array([evaluate_profile(p, t) for t in np.linspace(0.0, 2.0, 20001)])
    assert np.max(np.abs(np.diff(x[:, 3]))) < 1e-3  # no jump in the commanded rate
    np.testing.assert_array_equal(evaluate_profile(p, 0.0), 0.0)


# ---------------------------------------------------------------------------------------------
# Standing on the level board, 5 s, joint controllers alone.
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=["point", "hydroelastic"])
def stand5(request):
    return simulate_stand(StandConfig(duration=5.0, contact=request.param))


def test_stand_does_not_fall(stand5):
    z = stand5.signal("pelvis_z")
    assert stand5.t[-1] == pytest.approx(5.0, abs=0.011)
    assert np.all(np.isfinite(z))
    assert z.min() > 0.45  # the pelvis starts 0.506 m above the board
    assert np.degrees(stand5.signal("pelvis_tilt").max()) < 5.0
    assert not stand5.metrics["fell"]


def test_stand_pelvis_height_drift_below_5_mm(stand5):
    z = stand5.signal("pelvis_z")
    assert np.max(np.abs(z - z[0])) < 5e-3


def test_stand_foot_slip_below_1_mm(stand5):
    for s in "lr":
        xy = np.vstack([stand5.signal(f"{s}_foot_board_x"), stand5.signal(f"{s}_foot_board_y")])
        assert np.max(np.linalg.norm(xy - xy[:, :1], axis=0)) < 1e-3


def test_stand_ft_vertical_forces_sum_to_weight_above_sensors(stand5):
    weight = _weight_above_sensors("coman_like.urdf")
    after_first_steps = stand5.t >= 0.05
    fz = stand5.wrench_left[5] + stand5.wrench_right[5]
    assert np.max(np.abs(fz[after_first_steps] - weight)) / weight < 0.01
    # Both feet carry load (f_z > 0: the foot pushes up on the leg).
    assert np.all(stand5.wrench_left[5, after_first_steps] > 0.3 * weight / 2)
    assert np.all(stand5.wrench_right[5, after_first_steps] > 0.3 * weight / 2)


@pytest.mark.parametrize("contact", ["point", "hydroelastic"])
def test_rigid_variant_stands(contact):
    r = simulate_stand(StandConfig(duration=1.0, contact=contact, variant="rigid"))
    z = r.signal("pelvis_z")
    assert np.max(np.abs(z - z[0])) < 5e-3
    assert np.degrees(r.signal("pelvis_tilt").max()) < 5.0


# ---------------------------------------------------------------------------------------------
# Board tracking with the robot standing on it.
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tracking():
    """Experiment II profile, 1 s ramp-in + one 2.8 s period, legs following the board pitch."""
    config = StandConfig(
        duration=3.9,
        board_profile=BoardProfile.paper_experiment_ii(ramp_in=1.0),
        follow_board_pitch=True,
        log_period=2e-3,
    )
    return simulate_stand(config)


def test_board_tracking_error_below_0_2_deg_on_14_deg_2_8_s_profile(tracking):
    t = tracking.t
    expected = np.where(
        t >= 1.0,
        math.radians(-7.0) + math.radians(7.0) * np.cos(2 * math.pi * t / 2.8),
        np.nan,
    )
    pitch = tracking.signal("board_pitch")
    roll = tracking.signal("board_roll")
    late = t >= 1.0
    assert np.degrees(pitch[late].max() - pitch[late].min()) > 13.9
    assert np.degrees(np.max(np.abs(pitch[late] - expected[late]))) < 0.2
    # During the ramp-in too, against the commanded profile, and roll stays level.
    assert np.degrees(np.max(np.abs(pitch - tracking.board_desired[1]))) < 0.2
    assert np.degrees(np.max(np.abs(roll))) < 0.2


def test_robot_stays_up_while_board_moves(tracking):
    assert not tracking.metrics["fell"]
    assert tracking.signal("pelvis_z").min() > 0.45


# ---------------------------------------------------------------------------------------------
# Series-elastic joint under a known static load.
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("joint", "link", "torque", "stiffness", "scale"),
    [("l_knee", "l_shank", 8.0, 395.46, {}), ("r_elbow", "r_elbow_link", -3.0, 120.0, {}),
     ("l_knee", "l_shank", 8.0, 4 * 395.46, {"legs": 4.0, "arms": 0.5}),
     ("r_elbow", "r_elbow_link", -3.0, 0.5 * 120.0, {"legs": 4.0, "arms": 0.5})],
)
def test_sea_joint_deflects_by_load_over_stiffness(joint, link, torque, stiffness, scale):
    """Pelvis welded, no gravity, a pure moment about the joint axis (y) on the link; with
    ``scale``, the springs' stiffness multiplied per group (model.SpringScale)."""
    from pydrake.common.value import AbstractValue
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import (
        AddMultibodyPlant,
        ExternallyAppliedSpatialForce,
        MultibodyPlantConfig,
    )
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

    from slopebal_drake.robot import model

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=1e-3, discrete_contact_approximation="sap"), builder
    )
    robot = model.add_robot(plant, "series_elastic", add_springs=False)
    model.add_series_elastic_springs(plant, robot, model.SpringScale(**scale))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("pelvis"))
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    plant.Finalize()
    zero = ConstantVectorSource(np.zeros(2 * plant.num_actuators()))
    builder.Connect(
        builder.AddSystem(zero).get_output_port(), plant.get_desired_state_input_port(robot)
    )
    load = ExternallyAppliedSpatialForce()
    load.body_index = plant.GetBodyByName(link).index()
    load.p_BoBq_B = np.zeros(3)
    load.F_Bq_W = SpatialForce(np.array([0.0, torque, 0.0]), np.zeros(3))
    src = builder.AddSystem(ConstantValueSource(AbstractValue.Make([load])))
    builder.Connect(src.get_output_port(), plant.get_applied_spatial_force_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    pc = plant.GetMyContextFromRoot(sim.get_context())
    spring = plant.GetJointByName(joint)
    samples = []
    for t in np.arange(2.0, 3.0, 0.01):  # mean over the last second (lightly damped ringing)
        sim.AdvanceTo(t)
        samples.append(spring.get_angle(pc))
    expected = torque / stiffness
    assert np.mean(samples) == pytest.approx(expected, rel=0.05)


def test_rest_pose_is_settled_for_the_scaled_springs():
    """The settled rest pose is cached per configuration, spring scale included: with the leg
    springs 4x stiffer the ankle springs, which carry the lean of the nominal posture (18.5
    mrad at the data sheet's stiffness), deflect less than half as much."""
    from pydrake.multibody.plant import MultibodyPlant

    from slopebal_drake.robot import model
    from slopebal_drake.robot.plant import settled_robot_positions

    def ankle_deflection(config):
        plant = MultibodyPlant(1e-3)
        robot = model.add_robot(plant, "series_elastic")
        plant.Finalize()
        ctx = plant.CreateDefaultContext()
        plant.SetPositions(ctx, robot, settled_robot_positions(config))
        return plant.GetJointByName("l_ankle_pitch", robot).get_angle(ctx)

    nominal = ankle_deflection(PlantConfig())
    stiff = ankle_deflection(PlantConfig(spring_scale=model.SpringScale(legs=4.0)))
    assert abs(nominal) > 0.01
    assert 0 < stiff / nominal < 0.5


def test_spring_scale_on_the_rigid_robot_is_refused():
    from slopebal_drake.robot import model

    with pytest.raises(ValueError, match="spring_scale applies to the series-elastic robot"):
        PlantConfig(variant="rigid", spring_scale=model.SpringScale(legs=2.0))


@pytest.mark.parametrize("mu_sole", [1.0, 0.8])
def test_board_friction_gives_the_contact_its_coefficient_under_drakes_combination(mu_sole):
    """Drake combines two geometries' friction as their harmonic mean 2 a b / (a + b): the board
    value returned for a contact coefficient gives exactly that coefficient with the soles'."""
    for mu in (0.05, 0.25, mu_sole, 1.2 * mu_sole, 1.9 * mu_sole):
        b = board_friction_for_contact(mu, mu_sole)
        assert b > 0
        assert 2 * b * mu_sole / (b + mu_sole) == pytest.approx(mu, rel=1e-12)
    assert board_friction_for_contact(mu_sole, mu_sole) == pytest.approx(mu_sole, rel=1e-15)
    for bad in (0.0, -0.1, 2 * mu_sole):
        with pytest.raises(ValueError, match="sole-board friction must be in"):
            board_friction_for_contact(bad, mu_sole)

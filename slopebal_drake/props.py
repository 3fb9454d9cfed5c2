"""Extra bodies of the experiments: the impact pendulum (Exp. I) and the bottle (Exp. III).

Both are ordinary bodies in the same ``MultibodyPlant`` as the robot and the board, so the whole
experiment is simulated as one system.

Impact pendulum (Experiment I).  A point-like bob of mass ``m`` on a massless rod of length ``L``
hangs from a pivot welded to the world.  Its angle ``phi`` is measured from the downward vertical.
The pivot is placed so that the bob touches the robot's torso when ``phi`` equals the impact
angle (5 deg) at the target height; released from rest at ``phi_0`` (25 deg) it arrives with
speed ``v = sqrt(2 g L (cos phi_impact - cos phi_0))`` (1.15 m/s for the paper's numbers).
Until the release time a :class:`PendulumHold` system holds it at ``phi_0`` through the pendulum
actuator (gravity compensation plus a stiff PD); afterwards its torque is exactly zero.

Bottle (Experiment III).  A free cylinder of liquid-bottle size standing on a tray welded to the
waist (pelvis).  Its collision geometry is a ring of small spheres on its bottom and top rims
(robust, cheap point contact) and the tray is a thin box with a low rim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Cylinder, ProximityProperties, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import ContactResults, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, RevoluteJoint, SpatialInertia, UnitInertia
from pydrake.systems.framework import BasicVector, LeafSystem

GRAVITY = 9.81  # [m/s^2]


def impact_speed(length: float, release_angle_deg: float, impact_angle_deg: float) -> float:
    """Speed [m/s] of a pendulum bob released from rest, at the impact angle (energy balance)."""
    c0 = math.cos(math.radians(release_angle_deg))
    c1 = math.cos(math.radians(impact_angle_deg))
    if c1 <= c0:
        raise ValueError(
            "impact.impact_angle_deg must be smaller than impact.release_angle_deg "
            f"(got {impact_angle_deg} and {release_angle_deg})"
        )
    return math.sqrt(2.0 * GRAVITY * length * (c1 - c0))


def release_angle_for_speed(length: float, speed: float, impact_angle_deg: float) -> float:
    """Release angle [deg] that gives ``speed`` [m/s] at the impact angle."""
    c1 = math.cos(math.radians(impact_angle_deg))
    c0 = c1 - speed**2 / (2.0 * GRAVITY * length)
    if not -1.0 <= c0 <= 1.0:
        raise ValueError(
            f"impact speed {speed} m/s is not reachable with a {length} m pendulum "
            f"(at most {impact_speed(length, 180.0, impact_angle_deg):.2f} m/s)"
        )
    return math.degrees(math.acos(c0))


def _contact_props(friction: float = 1.0, dissipation: float = 5.0) -> ProximityProperties:
    props = ProximityProperties()
    props.AddProperty("material", "coulomb_friction", CoulombFriction(friction, friction))
    props.AddProperty("material", "hunt_crossley_dissipation", dissipation)
    props.AddProperty("material", "relaxation_time", 0.01)
    return props


@dataclass(frozen=True)
class PendulumGeometry:
    """Where the impact pendulum is, in the world frame W (x forward, y left, z up).

    Attributes:
        pivot: pivot position in W [m].
        sign: +1 if the bob swings in from +x (striking the robot's front, pushing it toward -x),
            -1 if it swings in from -x.
        length: rod length [m].
        bob_radius: radius of the bob's collision sphere [m].
    """

    pivot: tuple[float, float, float]
    sign: float
    length: float
    bob_radius: float


def add_impact_pendulum(
    plant: MultibodyPlant,
    *,
    mass: float,
    length: float,
    impact_angle_deg: float,
    target_point_W: np.ndarray,
    direction: str,
    bob_radius: float = 0.05,
    name: str = "impact_pendulum",
) -> PendulumGeometry:
    """Add the impact pendulum to ``plant`` (before ``Finalize``).

    Args:
        mass: bob mass [kg].
        length: pivot-to-bob-centre length [m].
        impact_angle_deg: angle from the vertical at which the bob's surface touches the target
            point [deg].
        target_point_W: the point of the torso's surface the bob strikes, in W [m] (3,).
        direction: ``"front"`` (bob comes from +x, pushes the robot backward) or ``"back"``.
        bob_radius: collision radius of the bob [m].

    Returns:
        The pendulum's geometry; its joint is named ``<name>_joint`` (angle from the downward
        vertical, positive toward the side the bob comes from) and its actuator
        ``<name>_actuator``.
    """
    if direction not in ("front", "back"):
        raise ValueError(f"impact.direction must be 'front' or 'back' (got {direction!r})")
    sign = 1.0 if direction == "front" else -1.0
    phi = math.radians(impact_angle_deg)
    target = np.asarray(target_point_W, dtype=float)
    # At angle phi the bob's centre is at pivot + L (sign sin phi, 0, -cos phi); its surface
    # touches the target when the centre is bob_radius further out along x.
    centre = target + np.array([sign * bob_radius, 0.0, 0.0])
    pivot = centre - length * np.array([sign * math.sin(phi), 0.0, -math.cos(phi)])

    instance = plant.AddModelInstance(name)
    inertia = SpatialInertia(mass, np.zeros(3), UnitInertia.SolidSphere(bob_radius))
    bob = plant.AddRigidBody(f"{name}_bob", instance, inertia)
    # The joint frame on the bob sits at the pivot: the bob's centre is L below it.
    X_BobJ = RigidTransform([0.0, 0.0, length])
    pivot_frame = plant.AddFrame(
        _fixed_frame(plant, f"{name}_pivot", plant.world_frame(), RigidTransform(pivot))
    )
    bob_frame = plant.AddFrame(_fixed_frame(plant, f"{name}_bob_joint_frame", bob.body_frame(),
                                            X_BobJ))
    # Rotation about -y by phi moves the bob toward +x (for sign = +1).
    joint = plant.AddJoint(
        RevoluteJoint(f"{name}_joint", pivot_frame, bob_frame, [0.0, -sign, 0.0])
    )
    plant.AddJointActuator(f"{name}_actuator", joint)
    plant.RegisterCollisionGeometry(bob, RigidTransform(), Sphere(bob_radius), f"{name}_bob",
                                    _contact_props(friction=0.3))
    plant.RegisterVisualGeometry(bob, RigidTransform(), Sphere(bob_radius), f"{name}_bob_visual",
                                 np.array([0.8, 0.2, 0.2, 1.0]))
    return PendulumGeometry(tuple(pivot), sign, length, bob_radius)


def _fixed_frame(plant, name, parent_frame, X_PF):
    return FixedOffsetFrame(name, parent_frame, X_PF)


def pendulum_swing_time(length: float, release_angle_deg: float, impact_angle_deg: float) -> float:
    """Time [s] a frictionless pendulum of ``length`` [m] released from rest at
    ``release_angle_deg`` takes to reach ``impact_angle_deg`` (both from the vertical).

    Integrated numerically (semi-implicit Euler, 0.1 ms; at most 5 s).
    """
    phi, w, t, dt = math.radians(release_angle_deg), 0.0, 0.0, 1e-4
    while phi > math.radians(impact_angle_deg) and t < 5.0:
        w += -GRAVITY / length * math.sin(phi) * dt
        phi += w * dt
        t += dt
    return t


def strike_time(impact) -> float:
    """Time [s] the bob reaches the impact angle: ``impact.release_time_s`` plus the swing
    (:func:`pendulum_swing_time`); ``impact`` is a scenario's
    :class:`~slopebal_drake.scenario.ImpactScenario`."""
    return impact.release_time_s + pendulum_swing_time(
        impact.length_m, impact.release_angle_deg, impact.impact_angle_deg)


class PendulumHold(LeafSystem):
    """Holds the impact pendulum at its release angle, lets it go, and optionally takes it back.

    .. pydrake_system::

        name: PendulumHold
        input_ports:
        - pendulum_state
        output_ports:
        - tau

    Ports:
        pendulum_state: ``[phi, phi_dot]`` (2,) [rad, rad/s] of the pendulum joint.
        tau: joint torque (1,) [N m]: ``m g L sin(phi) + k_p (phi_0 - phi) - k_d phi_dot``
            before ``release_time`` and from ``catch_time`` on (the experimenter takes the bob
            back to its release angle, off the robot), exactly 0 in between.
    """

    def __init__(self, mass: float, length: float, release_angle_deg: float,
                 release_time: float, kp: float = 400.0, kd: float = 40.0,
                 catch_time: float = math.inf):
        super().__init__()
        self._m, self._L = mass, length
        self._phi0 = math.radians(release_angle_deg)
        self._t_release = release_time
        self._t_catch = catch_time
        self._kp, self._kd = kp, kd
        self._state = self.DeclareVectorInputPort("pendulum_state", 2)
        self.DeclareVectorOutputPort("tau", BasicVector(1), self._calc)

    def _calc(self, context, output):
        if self._t_release <= context.get_time() < self._t_catch:
            output.SetAtIndex(0, 0.0)
            return
        phi, phidot = self._state.Eval(context)
        tau = (self._m * GRAVITY * self._L * math.sin(phi) + self._kp * (self._phi0 - phi)
               - self._kd * phidot)
        output.SetAtIndex(0, tau)


BOB_PUSH_FIELDS = ("force_x", "impulse_x", "phi", "phi_dot")


class BobPushMonitor(LeafSystem):
    """How hard the impact pendulum's bob pushes the robot: evaluation only.

    .. pydrake_system::

        name: BobPushMonitor
        input_ports:
        - contact_results
        - pendulum_state
        output_ports:
        - bob_push

    Ports:
        contact_results: the plant's ``ContactResults``.
        pendulum_state: ``[phi, phi_dot]`` (2,) [rad, rad/s] of the pendulum joint.
        bob_push: ``[f_x, J_x, phi, phi_dot]`` (4,), :data:`BOB_PUSH_FIELDS`: the x force the
            bob exerts on the robot, in W [N] (negative pushes the robot toward -x); its
            integral since the start [N s], summed every ``period`` (the plant's step, so the
            sum is the impulse of the steps' contact forces); the pendulum's angle and rate.

    Only point-pair contacts are read: the bob's sphere and the torso's shell carry no
    hydroelastic properties, so their contact is a point pair under either contact model.  The
    controller never reads this system.
    """

    def __init__(self, plant: MultibodyPlant, bob_body_name: str, period: float):
        super().__init__()
        self._bob = plant.GetBodyByName(bob_body_name).index()
        self._period = period
        self._results = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        self._state = self.DeclareVectorInputPort("pendulum_state", 2)
        self._impulse = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("bob_push", BasicVector(len(BOB_PUSH_FIELDS)), self._calc)

    def _force_x(self, context) -> float:
        results = self._results.Eval(context)
        fx = 0.0
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            if info.bodyB_index() == self._bob:  # contact_force() acts on body B, in W
                fx -= info.contact_force()[0]
            elif info.bodyA_index() == self._bob:
                fx += info.contact_force()[0]
        return fx

    def _update(self, context, discrete_state):
        impulse = context.get_discrete_state(self._impulse).GetAtIndex(0)
        discrete_state.get_mutable_vector(self._impulse).SetAtIndex(
            0, impulse + self._force_x(context) * self._period)

    def _calc(self, context, output):
        phi, phi_dot = self._state.Eval(context)
        output.SetFromVector([self._force_x(context),
                              context.get_discrete_state(self._impulse).GetAtIndex(0),
                              phi, phi_dot])


@dataclass(frozen=True)
class BottleGeometry:
    """The tray (welded to the waist) and the bottle standing on it."""

    tray_body: str
    bottle_body: str
    X_PelvisTray: RigidTransform
    tray_half_size: float
    height: float
    radius: float


def add_bottle(
    plant: MultibodyPlant,
    pelvis_body_name: str,
    *,
    mass: float,
    height: float,
    radius: float,
    X_PelvisTray: RigidTransform,
    tray_half_size: float = 0.07,
    name: str = "bottle",
) -> BottleGeometry:
    """Add a tray welded to the waist and a free bottle standing on it (before ``Finalize``).

    Args:
        pelvis_body_name: the body the tray is welded to (the waist).
        mass: bottle mass [kg]; height, radius: its size [m].
        X_PelvisTray: pose of the tray's top-surface centre in the pelvis frame.
        tray_half_size: half the tray's side [m].
    """
    instance = plant.AddModelInstance(name)
    pelvis = plant.GetBodyByName(pelvis_body_name)
    tray_inertia = SpatialInertia.SolidBoxWithMass(0.05, 2 * tray_half_size,
                                                    2 * tray_half_size, 0.01)
    tray = plant.AddRigidBody(f"{name}_tray", instance, tray_inertia)
    plant.WeldFrames(pelvis.body_frame(), tray.body_frame(), X_PelvisTray)
    props = _contact_props(friction=1.0)
    side = 2 * tray_half_size
    plant.RegisterCollisionGeometry(tray, RigidTransform([0, 0, -0.005]), Box(side, side, 0.01),
                                    f"{name}_tray", props)
    plant.RegisterVisualGeometry(tray, RigidTransform([0, 0, -0.005]), Box(side, side, 0.01),
                                 f"{name}_tray_visual", np.array([0.5, 0.5, 0.5, 1.0]))
    # A low rim keeps the bottle from sliding off only if it already slid a lot; it is there
    # because the real tray had one, not to hold a tipping bottle.
    for k, (dx, dy, sx, sy) in enumerate([(1, 0, 0.005, side), (-1, 0, 0.005, side),
                                          (0, 1, side, 0.005), (0, -1, side, 0.005)]):
        X = RigidTransform([dx * tray_half_size, dy * tray_half_size, 0.005])
        plant.RegisterCollisionGeometry(tray, X, Box(sx, sy, 0.01), f"{name}_rim{k}", props)

    inertia = SpatialInertia.SolidCylinderWithMass(mass, radius, height, [0, 0, 1])
    bottle = plant.AddRigidBody(f"{name}_body", instance, inertia)
    n_ring = 8
    r_s = 0.004
    for end, z in (("bottom", -0.5 * height + r_s), ("top", 0.5 * height - r_s)):
        for k in range(n_ring):
            a = 2 * math.pi * k / n_ring
            p = [(radius - r_s) * math.cos(a), (radius - r_s) * math.sin(a), z]
            plant.RegisterCollisionGeometry(bottle, RigidTransform(p), Sphere(r_s),
                                            f"{name}_{end}{k}", props)
    plant.RegisterVisualGeometry(bottle, RigidTransform(), Cylinder(radius, height),
                                 f"{name}_visual", np.array([0.8, 0.1, 0.1, 0.7]))
    return BottleGeometry(tray.name(), bottle.name(), X_PelvisTray, tray_half_size, height,
                          radius)


def bottle_tilt_deg(R_WBottle: RotationMatrix) -> float:
    """Angle [deg] between the bottle's axis and the world vertical."""
    z = R_WBottle.matrix()[:, 2]
    return math.degrees(math.acos(float(np.clip(z[2], -1.0, 1.0))))

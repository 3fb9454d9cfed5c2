"""COMAN-like humanoid: joint table, series-elastic table, geometry constants and plant helpers.

All numbers come from the project's COMAN data sheet notes (compiled from the published COMAN
papers, not shipped with the package; the sources are cited inline).
Frames follow ``docs/design.md``: world ``W`` x forward, y left, z up; base frame ``B`` with its
origin midway between the horizontal projections of the two ankle joints, on the sole plane.

The two URDFs in ``models/`` are generated from these tables by
:mod:`slopebal_drake.robot.urdf_writer`:

* ``coman_like.urdf`` (series-elastic): each joint ``J`` of :data:`SEA_STIFFNESS` is a motor
  joint ``J_motor`` (actuated, implicit PD, reflected rotor inertia) to a light rotor link
  ``J_rotor``, then the passive link-side joint ``J``; :func:`add_series_elastic_springs` puts a
  ``RevoluteSpring`` on ``J``. The link-side angle is ``q(J_motor) + q(J)``.
* ``coman_like_rigid.urdf``: the 23 joints themselves are actuated.

In both files the actuator that drives link-side joint ``J`` is named ``J``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# --------------------------------------------------------------------------------------------
# Joints (data sheet §2), COMAN's order: legs, waist, arms.
# --------------------------------------------------------------------------------------------
LEG_JOINTS = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_roll", "ankle_pitch")
WAIST_JOINTS = ("waist_roll", "waist_pitch", "waist_yaw")
ARM_JOINTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow")

JOINT_NAMES: tuple[str, ...] = (
    tuple(f"l_{j}" for j in LEG_JOINTS)
    + tuple(f"r_{j}" for j in LEG_JOINTS)
    + WAIST_JOINTS
    + tuple(f"l_{j}" for j in ARM_JOINTS)
    + tuple(f"r_{j}" for j in ARM_JOINTS)
)
"""The 23 link-side joints in COMAN's order (encoder order, ``Encoders`` ports ``q``/``v``)."""

NUM_JOINTS = len(JOINT_NAMES)  # 23

WAIST_ROLL_AXIS = (0.93969, 0.0, 0.34202)  # [-], roll axis tilted 20 deg (§2, WaistLat)


@dataclass(frozen=True)
class JointSpec:
    """Kinematic data of one link-side joint (data sheet §2, URDF set [S1]).

    Attributes:
        name: joint name (one of :data:`JOINT_NAMES`).
        axis: unit rotation axis in the parent (and child) link frame [-].
        lower: lower position limit [rad].
        upper: upper position limit [rad].
        effort: effort limit [N m] (placeholder "fake" value of the data sheet).
        velocity: velocity limit [rad/s] (placeholder).
    """

    name: str
    axis: tuple[float, float, float]
    lower: float
    upper: float
    effort: float = 50.0
    velocity: float = 4.0


_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


def _side_specs(side: str) -> list[JointSpec]:
    """Leg and arm joint specs of one side; the roll limits mirror (swap sign) on the left."""
    left = side == "l"

    def roll(lo_right: float, hi_right: float) -> tuple[float, float]:
        return (-hi_right, -lo_right) if left else (lo_right, hi_right)

    leg = [
        JointSpec(f"{side}_hip_pitch", _Y, -1.9199, 0.7854),
        JointSpec(f"{side}_hip_roll", _X, *roll(-1.0472, 0.4363)),
        JointSpec(f"{side}_hip_yaw", _Z, -0.8727, 0.8727),
        JointSpec(f"{side}_knee", _Y, -0.1745, 1.9199),
        JointSpec(f"{side}_ankle_roll", _X, -0.6109, 0.6109),
        JointSpec(f"{side}_ankle_pitch", _Y, -1.2217, 1.2217),
    ]
    arm = [
        JointSpec(f"{side}_shoulder_pitch", _Y, -3.4034, 1.6581),
        JointSpec(f"{side}_shoulder_roll", _X, *roll(-2.094, 0.31415)),
        JointSpec(f"{side}_shoulder_yaw", _Z, -1.5708, 1.5708),
        JointSpec(f"{side}_elbow", _Y, -2.3562, 0.0),
    ]
    return leg, arm


def _all_specs() -> dict[str, JointSpec]:
    l_leg, l_arm = _side_specs("l")
    r_leg, r_arm = _side_specs("r")
    waist = [
        JointSpec("waist_roll", WAIST_ROLL_AXIS, -0.5236, 0.5235),
        JointSpec("waist_pitch", _Y, -0.3491, 0.8727),
        JointSpec("waist_yaw", _Z, -1.3963, 1.3963),
    ]
    specs = {s.name: s for s in l_leg + r_leg + waist + l_arm + r_arm}
    assert tuple(specs) == JOINT_NAMES
    return specs


JOINT_SPECS: dict[str, JointSpec] = _all_specs()
"""Axis and limits of every link-side joint, keyed by name, in :data:`JOINT_NAMES` order."""

# --------------------------------------------------------------------------------------------
# Series-elastic actuators (data sheet §6 and §9).
# --------------------------------------------------------------------------------------------
SEA_LEG_STIFFNESS = 395.46  # [N m/rad], 415 spring in series with 8400 harmonic drive (§6)
SEA_ARM_STIFFNESS = 120.0  # [N m/rad], Robotran value (§6)
SEA_SPRING_DAMPING = 0.2  # [N m s/rad], spring damping DDs (§6: 0.198)

SEA_STIFFNESS: dict[str, float] = {
    **{f"{s}_{j}": SEA_LEG_STIFFNESS for s in "lr" for j in ("hip_pitch", "knee", "ankle_pitch")},
    "waist_pitch": SEA_LEG_STIFFNESS,
    "waist_yaw": SEA_LEG_STIFFNESS,
    **{
        f"{s}_{j}": SEA_ARM_STIFFNESS
        for s in "lr"
        for j in ("shoulder_pitch", "shoulder_roll", "elbow")
    },
}
"""Spring stiffness [N m/rad] of every series-elastic joint, keyed by link-side joint name."""

SEA_JOINTS: tuple[str, ...] = tuple(n for n in JOINT_NAMES if n in SEA_STIFFNESS)
"""The 14 series-elastic joints, in :data:`JOINT_NAMES` order."""

SPRING_GROUPS: dict[str, tuple[str, ...]] = {
    "legs": ("hip_pitch", "knee", "ankle_pitch"),
    "waist": ("waist_pitch", "waist_yaw"),
    "arms": ("shoulder_pitch", "shoulder_roll", "elbow"),
}
"""The series-elastic joints by group (joint names without the ``l_``/``r_`` side prefix)."""

MAX_SPRING_SCALE = 20.0
"""Largest stiffness multiplier :class:`SpringScale` accepts. The ``RevoluteSpring`` is an
explicit force in SAP (drake notes §3): with every spring 40x, Experiment I's run at 1.15 m/s
went unstable 1.2 s after the strike (soles to 35 deg, COM 16 cm forward within 0.1 s) while
at 20x it recovered and stood for the 6 s."""


@dataclass(frozen=True)
class SpringScale:
    """Multipliers of the data sheet's spring stiffness (:data:`SEA_STIFFNESS`), per group.

    A what-if for the series-elastic robot, e.g. how stiff its joints would have to be to
    survive an impact; 1 is the data sheet's COMAN. Each must be in
    ``(0, MAX_SPRING_SCALE]``.

    Attributes:
        legs: hip pitch, knee and ankle pitch springs (both legs) [-].
        waist: waist pitch and yaw springs [-].
        arms: shoulder pitch, shoulder roll and elbow springs (both arms) [-].
    """

    legs: float = 1.0
    waist: float = 1.0
    arms: float = 1.0

    def __post_init__(self):
        for group in SPRING_GROUPS:
            value = getattr(self, group)
            if not 0.0 < value <= MAX_SPRING_SCALE:
                raise ValueError(
                    f"spring_scale.{group} must be in (0, {MAX_SPRING_SCALE:g}] (got {value})"
                )

    def of(self, joint_name: str) -> float:
        """The multiplier of link-side joint ``joint_name`` (1 for a joint without a spring)."""
        base = joint_name[2:] if joint_name[:2] in ("l_", "r_") else joint_name
        for group, joints in SPRING_GROUPS.items():
            if base in joints:
                return getattr(self, group)
        return 1.0

    def is_nominal(self) -> bool:
        """True if every spring has the data sheet's stiffness."""
        return all(getattr(self, g) == 1.0 for g in SPRING_GROUPS)


ROTOR_INERTIA = 5.4e-6 + 8.47e-6  # [kg m^2], motor + harmonic drive wave generator (§6)
GEAR_RATIO = 100.0  # [-], CSD-17 100:1 (§6)
REFLECTED_INERTIA = ROTOR_INERTIA * GEAR_RATIO**2  # [kg m^2], 0.1387 (§6)
ROTOR_LINK_MASS = 1e-3  # [kg], the light link between motor joint and spring (SEA file only)

MOTOR_SUFFIX = "_motor"  # motor-side joint of a series-elastic joint
ROTOR_SUFFIX = "_rotor"  # rotor link of a series-elastic joint


@dataclass(frozen=True)
class PdGains:
    """Implicit joint PD gains used by Drake's ``PdControllerGains``.

    Attributes:
        kp: proportional gain [N m/rad].
        kd: derivative gain [N m s/rad].
    """

    kp: float
    kd: float


def _gains(kp: float) -> PdGains:
    # Critical damping of the reflected rotor inertia: kd = 2 sqrt(kp J_m).
    return PdGains(kp, round(2.0 * np.sqrt(kp * REFLECTED_INERTIA), 1))


_GROUP_KP = {  # [N m/rad], Gazebo position gains of the data sheet (§7)
    "hip_pitch": 3000.0,
    "hip_roll": 5000.0,
    "hip_yaw": 3000.0,
    "knee": 3000.0,
    "ankle_roll": 4000.0,
    "ankle_pitch": 3000.0,
    "waist_roll": 1000.0,
    "waist_pitch": 1000.0,
    "waist_yaw": 1000.0,
    "shoulder_pitch": 1000.0,
    "shoulder_roll": 1000.0,
    "shoulder_yaw": 600.0,
    "elbow": 1000.0,
}

JOINT_GAINS: dict[str, PdGains] = {
    n: _gains(_GROUP_KP[n[2:] if n[:2] in ("l_", "r_") else n]) for n in JOINT_NAMES
}
"""Motor-side (SEA file) or joint (rigid file) PD gains, keyed by link-side joint name."""

# --------------------------------------------------------------------------------------------
# Geometry (data sheet §2, §4, §5).
# --------------------------------------------------------------------------------------------
HIP_PITCH_Y = 0.023  # [m], hip pitch axes at y = +-0.023 in the pelvis frame
HIP_ROLL_Y = 0.0726  # [m], hip roll axes and the legs at y = +-0.0726
THIGH_UPPER = 0.1024  # [m], hip roll -> hip yaw
THIGH_LOWER = 0.1234  # [m], hip yaw -> knee
SHANK = 0.201  # [m], knee -> ankle
ANKLE_TO_SOLE = 0.09  # [m], ankle joint above the sole (URDF value)
ANKLE_TO_FT = 0.065  # [m], F/T sensor origin below the ankle joint (§5)

FOOT_LENGTH = 0.19  # [m]
FOOT_WIDTH = 0.10  # [m]
FOOT_HEEL = 0.06  # [m], ankle joint ahead of the heel edge
FOOT_TOE = FOOT_LENGTH - FOOT_HEEL  # [m], 0.13: toe edge ahead of the ankle
FOOT_X_MIN, FOOT_X_MAX = -FOOT_HEEL, FOOT_TOE  # [m], sole extent in the ankle frame
FOOT_Y_HALF = FOOT_WIDTH / 2  # [m]

SUPPORT_POLYGON_B = np.array(
    [
        [FOOT_X_MAX, HIP_ROLL_Y + FOOT_Y_HALF],
        [FOOT_X_MIN, HIP_ROLL_Y + FOOT_Y_HALF],
        [FOOT_X_MIN, -HIP_ROLL_Y - FOOT_Y_HALF],
        [FOOT_X_MAX, -HIP_ROLL_Y - FOOT_Y_HALF],
    ]
)
"""Corners (x, y) [m] of the two-foot support polygon in ``B`` at the nominal stance."""

P_BS_LEFT = np.array([0.0, HIP_ROLL_Y, ANKLE_TO_SOLE - ANKLE_TO_FT])  # [m], (0, 0.0726, 0.025)
P_BS_RIGHT = np.array([0.0, -HIP_ROLL_Y, ANKLE_TO_SOLE - ANKLE_TO_FT])  # [m]
"""F/T sensor origins in ``B`` with the feet flat at the nominal stance (``R_BS = I``)."""

P_PELVIS_IMU = np.array([-0.072, -0.0068, 0.044])  # [m], IMU origin in the pelvis frame (§5)

SOLE_CONTACT_RADIUS = 0.005  # [m], sole-corner spheres (point contact)
FOOT_PAD_THICKNESS = 0.02  # [m], hydroelastic compliant pad (bottom = sole plane)
FOOT_PAD_MODULUS = 1.0e7  # [Pa], rubber pad (drake notes §4: >= 1e7 holds 31 kg)
FRICTION = 1.0  # [-], static and dynamic Coulomb friction (data sheet §7: Gazebo mu 1.0)

# --------------------------------------------------------------------------------------------
# Nominal stance: slightly bent knees; the pelvis stays upright (sum of pitch joints = 0).
# --------------------------------------------------------------------------------------------
NOMINAL_HIP_PITCH = -0.10  # [rad], thigh leans forward
NOMINAL_KNEE = 0.40  # [rad]
NOMINAL_ANKLE_PITCH = -(NOMINAL_HIP_PITCH + NOMINAL_KNEE)  # [rad], keeps the foot flat
NOMINAL_SHOULDER_ROLL = 0.10  # [rad], arms slightly away from the torso (left +, right -)
NOMINAL_ELBOW = -0.30  # [rad], forearms slightly forward


def nominal_posture() -> dict[str, float]:
    """Nominal standing posture, link-side joint angles [rad] keyed by name.

    Knees bent by 0.4 rad, the pelvis upright and the feet flat and parallel, so that the
    ankles stay at y = +-0.0726 under the hips and the COM is over the middle of the feet.
    """
    q = dict.fromkeys(JOINT_NAMES, 0.0)
    for s in "lr":
        q[f"{s}_hip_pitch"] = NOMINAL_HIP_PITCH
        q[f"{s}_knee"] = NOMINAL_KNEE
        q[f"{s}_ankle_pitch"] = NOMINAL_ANKLE_PITCH
        q[f"{s}_elbow"] = NOMINAL_ELBOW
    q["l_shoulder_roll"] = NOMINAL_SHOULDER_ROLL
    q["r_shoulder_roll"] = -NOMINAL_SHOULDER_ROLL
    return q


def nominal_posture_vector() -> np.ndarray:
    """:func:`nominal_posture` as a (23,) array in :data:`JOINT_NAMES` order [rad]."""
    q = nominal_posture()
    return np.array([q[n] for n in JOINT_NAMES])


# --------------------------------------------------------------------------------------------
# Frames of the feet and the base frame B.
# --------------------------------------------------------------------------------------------
P_FOOT_SOLE = np.array([0.0, 0.0, -(ANKLE_TO_SOLE - ANKLE_TO_FT)])  # [m], sole point under the
# ankle, in the foot (= F/T sensor) frame; the foot frame is parallel to the ankle frame.
FOOT_BODIES = ("l_foot", "r_foot")
FT_SENSOR_BODIES = ("l_ft_sensor", "r_ft_sensor")
FT_JOINTS = ("l_ft_joint", "r_ft_joint")
PELVIS_BODY = "pelvis"
IMU_BODY = "imu"


def base_frame_from_feet(X_WL, X_WR):
    """True base frame ``B`` from the two foot (F/T) frame poses.

    The origin is the midpoint of the two sole points under the ankles (both on the sole plane
    when the feet are flat); z is the mean foot normal; x is the mean foot x axis made
    orthogonal to z.

    Args:
        X_WL: pose of ``l_foot`` in ``W`` (RigidTransform).
        X_WR: pose of ``r_foot`` in ``W`` (RigidTransform).

    Returns:
        RigidTransform X_WB.
    """
    from pydrake.math import RigidTransform, RotationMatrix

    RL, RR = X_WL.rotation().matrix(), X_WR.rotation().matrix()
    z = RL[:, 2] + RR[:, 2]
    z /= np.linalg.norm(z)
    x = RL[:, 0] + RR[:, 0]
    x -= z * (x @ z)
    x /= np.linalg.norm(x)
    y = np.array([z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]])
    p = 0.5 * (X_WL.multiply(P_FOOT_SOLE) + X_WR.multiply(P_FOOT_SOLE))
    return RigidTransform(RotationMatrix(np.column_stack([x, y, z])), p)


# --------------------------------------------------------------------------------------------
# Plant helpers.
# --------------------------------------------------------------------------------------------
VARIANTS = ("series_elastic", "rigid")


def robot_url(variant: str = "series_elastic") -> str:
    """``package://coman_like/...`` URL of the robot variant ("series_elastic" or "rigid")."""
    from slopebal_drake.paths import model_url
    from slopebal_drake.robot.urdf_writer import VARIANT_FILES

    if variant not in VARIANT_FILES:
        raise ValueError(
            f"unknown robot variant {variant!r}; expected one of {list(VARIANT_FILES)}"
        )
    return model_url(VARIANT_FILES[variant])


def add_robot(plant, variant: str = "series_elastic", *, add_springs: bool = True):
    """Parse the robot URDF into ``plant`` (before Finalize) and return its model instance.

    For the series-elastic variant the springs are added too (unless ``add_springs`` is False),
    see :func:`add_series_elastic_springs`.
    """
    from pydrake.multibody.parsing import Parser

    from slopebal_drake.paths import configure_parser

    parser = Parser(plant)
    configure_parser(parser)
    (instance,) = parser.AddModels(url=robot_url(variant))
    if variant == "series_elastic" and add_springs:
        add_series_elastic_springs(plant, instance)
    return instance


def add_series_elastic_springs(plant, model_instance, scale: SpringScale = SpringScale()) -> list:
    """Add a ``RevoluteSpring`` on every passive link-side joint of a series-elastic robot.

    Must be called before ``plant.Finalize()``. The joint ``J`` that follows motor joint
    ``J_motor`` gets stiffness :data:`SEA_STIFFNESS` times ``scale.of(J)`` [N m/rad] about
    nominal angle 0, and its (implicit) joint damping is set to :data:`SEA_SPRING_DAMPING`
    [N m s/rad]. Joints without a ``_motor`` twin (the rigid variant) are left alone.

    Returns:
        The list of added ``RevoluteSpring`` force elements (empty for the rigid variant).
    """
    from pydrake.multibody.tree import RevoluteSpring

    springs = []
    for name, k in SEA_STIFFNESS.items():
        if not plant.HasJointNamed(name + MOTOR_SUFFIX, model_instance):
            continue
        joint = plant.GetJointByName(name, model_instance)
        joint.set_default_damping(SEA_SPRING_DAMPING)
        springs.append(plant.AddForceElement(RevoluteSpring(joint, 0.0, k * scale.of(name))))
    return springs


def is_series_elastic(plant, model_instance) -> bool:
    """True if the model instance has motor-side joints (``<J>_motor``)."""
    return any(plant.HasJointNamed(n + MOTOR_SUFFIX, model_instance) for n in SEA_JOINTS)


def actuated_joint_names(plant, model_instance) -> list[str]:
    """Link-side joint names of the instance's actuators, in JointActuatorIndex order.

    This is the layout of the plant's desired-state port ``[qd; vd]`` (each half in this order).
    """
    names = []
    for index in plant.GetJointActuatorIndices(model_instance):
        joint = plant.get_joint_actuator(index).joint().name()
        names.append(joint.removesuffix(MOTOR_SUFFIX))
    return names


def actuator_permutation(plant, model_instance) -> np.ndarray:
    """Indices ``p`` such that ``x_actuator_order = x_joint_names_order[p]`` (shape (23,))."""
    return np.array([JOINT_NAMES.index(n) for n in actuated_joint_names(plant, model_instance)])


def desired_state_from_posture(plant, model_instance, q, v=None) -> np.ndarray:
    """Desired-state vector ``[qd; vd]`` (actuator order) from link-side ``q`` (23) [rad].

    Args:
        q: link-side joint angles in :data:`JOINT_NAMES` order [rad].
        v: link-side joint rates [rad/s], zeros if None.
    """
    p = actuator_permutation(plant, model_instance)
    q = np.asarray(q, dtype=float)
    v = np.zeros(NUM_JOINTS) if v is None else np.asarray(v, dtype=float)
    return np.concatenate([q[p], v[p]])


class LinkSideMap:
    """Maps an instance's generalized positions/velocities to the 23 link-side joints.

    For a series-elastic joint the link-side angle is ``q(J_motor) + q(J)``; otherwise it is
    ``q(J)``. The maps are sparse selection matrices, so ``q_link = Sq @ q_instance`` and
    ``v_link = Sv @ v_instance`` (:data:`JOINT_NAMES` order; instance state as returned by
    ``plant.GetPositions(context, instance)``).

    Attributes:
        Sq: (23, nq_instance) array.
        Sv: (23, nv_instance) array.
        motor_q: (23,) index into the instance positions of the motor joint, -1 if none.
        link_q: (23,) index of the link-side joint position.
    """

    def __init__(self, plant, model_instance):
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(model_instance)]
        q0 = min(j.position_start() for j in joints)
        v0 = min(j.velocity_start() for j in joints)
        nq = plant.num_positions(model_instance)
        nv = plant.num_velocities(model_instance)
        self.Sq = np.zeros((NUM_JOINTS, nq))
        self.Sv = np.zeros((NUM_JOINTS, nv))
        self.motor_q = -np.ones(NUM_JOINTS, dtype=int)
        self.link_q = np.zeros(NUM_JOINTS, dtype=int)
        self.link_v = np.zeros(NUM_JOINTS, dtype=int)
        self.motor_v = -np.ones(NUM_JOINTS, dtype=int)
        for i, name in enumerate(JOINT_NAMES):
            j = plant.GetJointByName(name, model_instance)
            self.link_q[i], self.link_v[i] = j.position_start() - q0, j.velocity_start() - v0
            self.Sq[i, self.link_q[i]] = 1.0
            self.Sv[i, self.link_v[i]] = 1.0
            if plant.HasJointNamed(name + MOTOR_SUFFIX, model_instance):
                jm = plant.GetJointByName(name + MOTOR_SUFFIX, model_instance)
                self.motor_q[i], self.motor_v[i] = (
                    jm.position_start() - q0,
                    jm.velocity_start() - v0,
                )
                self.Sq[i, self.motor_q[i]] = 1.0
                self.Sv[i, self.motor_v[i]] = 1.0

    def joint_positions(self, q_instance) -> np.ndarray:
        """Link-side angles (23,) [rad] from the instance positions."""
        return self.Sq @ q_instance

    def joint_velocities(self, v_instance) -> np.ndarray:
        """Link-side rates (23,) [rad/s] from the instance velocities."""
        return self.Sv @ v_instance

    def spring_deflections(self, q_instance) -> np.ndarray:
        """Spring deflection ``q(J)`` (23,) [rad] of each SEA joint; 0 for the rigid ones."""
        out = np.zeros(NUM_JOINTS)
        sea = self.motor_q >= 0
        out[sea] = np.asarray(q_instance)[self.link_q[sea]]
        return out


def set_joint_posture(plant, context, model_instance, q, deflection=None) -> None:
    """Set link-side posture ``q`` (23, JOINT_NAMES order) [rad] in ``context``.

    For series-elastic joints the motor joint takes ``q - deflection`` and the spring joint
    ``deflection`` (default 0), so the link-side angle is ``q``. The floating base is untouched.
    """
    d = np.zeros(NUM_JOINTS) if deflection is None else np.asarray(deflection, dtype=float)
    for i, name in enumerate(JOINT_NAMES):
        if plant.HasJointNamed(name + MOTOR_SUFFIX, model_instance):
            plant.GetJointByName(name + MOTOR_SUFFIX, model_instance).set_angle(
                context, q[i] - d[i]
            )
            plant.GetJointByName(name, model_instance).set_angle(context, d[i])
        else:
            plant.GetJointByName(name, model_instance).set_angle(context, q[i])


def set_default_joint_posture(plant, model_instance, q) -> None:
    """Like :func:`set_joint_posture` for the model defaults (after Finalize), no deflection."""
    for i, name in enumerate(JOINT_NAMES):
        if plant.HasJointNamed(name + MOTOR_SUFFIX, model_instance):
            plant.GetJointByName(name + MOTOR_SUFFIX, model_instance).set_default_angle(q[i])
            plant.GetJointByName(name, model_instance).set_default_angle(0.0)
        else:
            plant.GetJointByName(name, model_instance).set_default_angle(q[i])


def pelvis_pose_for_stance(plant, context, model_instance, X_WB_target):
    """Pelvis pose that puts the robot's base frame ``B`` (feet flat) at ``X_WB_target``.

    Uses the joint posture already in ``context``; the feet must be flat and coplanar in that
    posture (true for :func:`nominal_posture`), so both soles lie on B's x-y plane.

    Returns:
        RigidTransform X_WP of the pelvis.
    """
    from pydrake.math import RigidTransform

    pelvis = plant.GetBodyByName(PELVIS_BODY, model_instance)
    lf = plant.GetBodyByName(FOOT_BODIES[0], model_instance)
    rf = plant.GetBodyByName(FOOT_BODIES[1], model_instance)
    X_WP = plant.EvalBodyPoseInWorld(context, pelvis)
    X_PL = X_WP.InvertAndCompose(plant.EvalBodyPoseInWorld(context, lf))
    X_PR = X_WP.InvertAndCompose(plant.EvalBodyPoseInWorld(context, rf))
    X_PB = base_frame_from_feet(X_PL, X_PR)
    return RigidTransform(X_WB_target.multiply(X_PB.inverse()))


def make_controller_plant():
    """Kinematic model for controllers: a ``MultibodyPlant(0.0)`` of the rigid URDF, finalized.

    No SceneGraph is attached (collision geometry is skipped).

    Returns:
        (plant, model_instance).
    """
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    instance = add_robot(plant, "rigid")
    plant.Finalize()
    return plant, instance


def nominal_com_in_base(posture=None) -> np.ndarray:
    """COM position in ``B`` [m] of the controller's kinematic model (rigid, flat feet).

    Args:
        posture: link-side posture (23, :data:`JOINT_NAMES`) [rad] whose feet are flat and
            coplanar; default :func:`nominal_posture`.
    """
    from pydrake.math import RigidTransform

    plant, instance = make_controller_plant()
    context = plant.CreateDefaultContext()
    q = nominal_posture_vector() if posture is None else np.asarray(posture, dtype=float)
    set_joint_posture(plant, context, instance, q)
    X_WP = pelvis_pose_for_stance(plant, context, instance, RigidTransform())
    plant.SetFreeBodyPose(context, plant.GetBodyByName(PELVIS_BODY, instance), X_WP)
    return plant.CalcCenterOfMassPositionInWorld(context)


def upright_stance_posture(roll: float = 0.0, pitch: float = 0.0, *, tol: float = 1e-6):
    """Link-side posture that stands upright on a board tilted by ``[roll, pitch]`` [rad].

    Solves an inverse-kinematics problem on the rigid kinematic model: both feet flat on the
    board at their nominal places in ``B`` (``B`` = board surface frame at the world origin),
    the pelvis level (same orientation as in the nominal stance), the COM on the vertical
    through the nominal COM point of ``B``'s plane, the waist and arms at their nominal angles
    and the leg joints as close as possible to :func:`nominal_posture`. On a flat board it
    returns the nominal posture.

    Returns:
        (23,) array of link-side joint angles [rad] in :data:`JOINT_NAMES` order.

    Raises:
        RuntimeError: if the solver fails.
    """
    from pydrake.math import RigidTransform, RotationMatrix
    from pydrake.multibody.inverse_kinematics import (
        ComPositionConstraint,
        InverseKinematics,
    )
    from pydrake.solvers import Solve

    from slopebal_drake.robot.board import board_rotation

    q_nom = nominal_posture_vector()
    if roll == 0.0 and pitch == 0.0:
        return q_nom
    plant, instance = make_controller_plant()
    context = plant.CreateDefaultContext()
    set_joint_posture(plant, context, instance, q_nom)
    pelvis = plant.GetBodyByName(PELVIS_BODY, instance)
    plant.SetFreeBodyPose(
        context, pelvis, pelvis_pose_for_stance(plant, context, instance, RigidTransform())
    )
    com_nom_B = plant.CalcCenterOfMassPositionInWorld(context)
    q_start = plant.GetPositions(context)

    X_WB = RigidTransform(RotationMatrix(board_rotation(roll, pitch)), np.zeros(3))
    ik = InverseKinematics(plant, with_joint_limits=True)
    q = ik.q()
    W = plant.world_frame()
    for body, p_B in zip(FOOT_BODIES, (P_BS_LEFT, P_BS_RIGHT), strict=True):
        frame = plant.GetFrameByName(body, instance)
        p_W = X_WB.multiply(p_B)
        ik.AddPositionConstraint(frame, np.zeros(3), W, p_W - tol, p_W + tol)
        ik.AddOrientationConstraint(frame, RotationMatrix(), W, X_WB.rotation(), 1e-5)
    ik.AddOrientationConstraint(pelvis.body_frame(), RotationMatrix(), W, RotationMatrix(), 1e-5)
    prog = ik.get_mutable_prog()
    r = prog.NewContinuousVariables(3, "com")
    prog.AddConstraint(ComPositionConstraint(plant, None, W, ik.context()), np.concatenate([q, r]))
    target = X_WB.multiply(np.array([com_nom_B[0], com_nom_B[1], 0.0]))
    prog.AddBoundingBoxConstraint(target[:2] - 1e-4, target[:2] + 1e-4, r[:2])
    weights = np.zeros(plant.num_positions())
    link = LinkSideMap(plant, instance)
    weights[link.link_q] = 1.0
    prog.AddQuadraticErrorCost(np.diag(weights), q_start, q)
    for i, name in enumerate(JOINT_NAMES):  # the upper body keeps its nominal posture
        if name[2:] not in LEG_JOINTS:
            k = link.link_q[i]
            prog.AddBoundingBoxConstraint(q_start[k], q_start[k], q[k])
    prog.SetInitialGuess(q, q_start)
    prog.SetInitialGuess(r, com_nom_B)
    result = Solve(prog)
    if not result.is_success():
        raise RuntimeError(
            f"upright_stance_posture({roll}, {pitch}) failed: {result.get_solution_result()}"
        )
    return link.joint_positions(result.GetSolution(q))

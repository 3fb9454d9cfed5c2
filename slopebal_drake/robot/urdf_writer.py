"""Generate the COMAN-like URDFs in ``models/`` from the data sheet's numbers.

Run ``python -m slopebal_drake.robot.urdf_writer`` to rewrite ``models/coman_like.urdf``
(series-elastic) and ``models/coman_like_rigid.urdf`` (rigid); a test checks that the committed
files equal :func:`generate_urdf`'s output.

The kinematic and joint data come from :mod:`slopebal_drake.robot.model`; the link masses,
centres of mass and inertias below are data sheet §3 (URDF set [S1]) and §9 (proposed values for
the placeholder forearm, wrist and hand). The right side is tabulated; the left mirrors y (COM y,
``Ixy`` and ``Iyz`` change sign).

Contact geometry. Every foot carries both collision models and the plant picks one by a
collision filter (see :mod:`slopebal_drake.robot.plant`):

* ``<s>_sole_corner_<k>``: four spheres of radius :data:`~model.SOLE_CONTACT_RADIUS` whose
  bottoms touch the sole plane at the corners of the 0.19 x 0.10 m sole (compliant point contact);
* ``<s>_foot_pad``: a compliant-hydroelastic box, 0.19 x 0.10 x 0.02 m, bottom on the sole plane.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from slopebal_drake.paths import models_dir
from slopebal_drake.robot import model as m

SEA_FILE = "coman_like.urdf"
RIGID_FILE = "coman_like_rigid.urdf"
VARIANT_FILES = {"series_elastic": SEA_FILE, "rigid": RIGID_FILE}

SEA_DEFLECTION_LIMIT = 0.6  # [rad], hard stop of a spring joint's deflection
POINT_CONTACT_STIFFNESS = 1.0e6  # [N/m], per sole-corner sphere
CONTACT_RELAXATION_TIME = 0.01  # [s], SAP linear Kelvin-Voigt dissipation
HUNT_CROSSLEY_DISSIPATION = 5.0  # [s/m], used by the non-SAP approximations only
PAD_RESOLUTION_HINT = 0.02  # [m]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Inertial:
    """Mass properties of a link.

    Attributes:
        mass: [kg].
        com: centre of mass in the link frame [m].
        inertia: (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) about the COM, link axes [kg m^2].
    """

    mass: float
    com: Vec3
    inertia: tuple[float, float, float, float, float, float]

    def mirrored(self) -> Inertial:
        """The left-side twin of a right-side link (y -> -y)."""
        ixx, iyy, izz, ixy, ixz, iyz = self.inertia
        cx, cy, cz = self.com
        return Inertial(self.mass, (cx, -cy, cz), (ixx, iyy, izz, -ixy, ixz, -iyz))

    def scaled(self, mass: float) -> Inertial:
        """Same COM and shape with another mass (inertia scaled proportionally)."""
        k = mass / self.mass
        return Inertial(mass, self.com, tuple(k * i for i in self.inertia))


def _diag(ixx: float, iyy: float, izz: float, ixy=0.0, ixz=0.0, iyz=0.0):
    return (ixx, iyy, izz, ixy, ixz, iyz)


def _box_inertia(mass: float, size: Vec3) -> tuple[float, ...]:
    a, b, c = size
    return _diag(
        mass * (b * b + c * c) / 12, mass * (a * a + c * c) / 12, mass * (a * a + b * b) / 12
    )


# Right-side (or central) links, data sheet §3 / §9.
PELVIS = Inertial(
    1.80087, (-0.0264, -0.0006, 0.0526), _diag(5.103e-3, 6.242e-3, 2.452e-3, ixz=1.692e-3)
)
HIP_MOTOR = Inertial(0.89258, (-0.0003, -0.0236, -0.0003), _diag(4.767e-4, 5.458e-4, 5.127e-4))
THIGH_UPPER = Inertial(
    1.02461, (0.0013, -0.0169, -0.0589), _diag(9.166e-4, 1.0485e-3, 6.864e-4, iyz=2.55e-5)
)
THIGH_LOWER = Inertial(
    1.70011, (0.0010, 0.0007, -0.0757), _diag(3.898e-3, 3.936e-3, 9.022e-4, iyz=4.52e-5)
)
SHANK = Inertial(
    1.40982, (0.0025, -0.0053, -0.0860), _diag(4.060e-3, 4.006e-3, 1.241e-3, iyz=5.19e-4)
)
ANKLE_MOTOR = Inertial(0.72992, (0.0009, -0.0009, 0.0002), _diag(3.203e-4, 3.658e-4, 3.607e-4))
FOOT_TOTAL = Inertial(
    0.66647,
    (0.0097, -0.0090, -0.0431),
    _diag(1.294e-3, 1.585e-3, 1.333e-3, ixz=2.01e-4, iyz=2.76e-4),
)
# The data sheet's foot (0.666 kg) is split across the chain ankle -> F/T sensor -> sole plate:
FT_SENSOR_MASS = 0.05  # [kg], sensor body, on the leg side of the measurement
SOLE_PLATE_MASS = 0.15  # [kg], below the sensor (not measured by it)
SOLE_PLATE_SIZE = (m.FOOT_LENGTH, m.FOOT_WIDTH, m.ANKLE_TO_SOLE - m.ANKLE_TO_FT)  # [m]
SOLE_PLATE_CENTER_IN_FT = (
    (m.FOOT_X_MAX + m.FOOT_X_MIN) / 2,
    0.0,
    -(m.ANKLE_TO_SOLE - m.ANKLE_TO_FT) / 2,
)  # [m], in the F/T sensor (= foot) frame
ANKLE = FOOT_TOTAL.scaled(FOOT_TOTAL.mass - FT_SENSOR_MASS - SOLE_PLATE_MASS)
FT_SENSOR = Inertial(FT_SENSOR_MASS, (0.0, 0.0, 0.0), _diag(1e-5, 1e-5, 1.5e-5))
SOLE_PLATE = Inertial(
    SOLE_PLATE_MASS, SOLE_PLATE_CENTER_IN_FT, _box_inertia(SOLE_PLATE_MASS, SOLE_PLATE_SIZE)
)

WAIST_ROLL_LINK = Inertial(
    0.54589, (0.0004, -0.0098, 0.0330), _diag(9.713e-4, 7.469e-4, 6.220e-4, iyz=-1.75e-4)
)
WAIST_PITCH_LINK = Inertial(
    0.75398, (-0.0021, 0.0034, -0.0010), _diag(3.409e-4, 3.958e-4, 3.745e-4)
)
TORSO = Inertial(6.36172, (-0.0359, 0.0, 0.1176), _diag(3.409e-2, 3.012e-2, 2.530e-2, ixz=-7.56e-4))
# The torso shell, a box in the torso frame (at the waist yaw joint) [m]: its visual, and the
# collision geometry the impact pendulum strikes (slopebal_drake.diagram); 0.67-0.92 m above
# the soles in the standing posture (the data sheet's shell top: 0.927 m at the zero pose).
TORSO_SHELL_SIZE = (0.16, 0.22, 0.26)
TORSO_SHELL_CENTER = (-0.03, 0.0, 0.12)

SHOULDER_PITCH_LINK = Inertial(
    0.56782, (0.0100, -0.0387, 0.0002), _diag(7.834e-4, 6.340e-4, 1.008e-3, ixy=1.90e-4)
)
SHOULDER_ROLL_LINK = Inertial(0.77684, (-0.0039, 0.0, -0.0049), _diag(4.581e-4, 4.309e-4, 3.417e-4))
UPPER_ARM = Inertial(
    1.04623,
    (0.0023, -0.0071, -0.0575),
    _diag(3.093e-3, 2.918e-3, 8.083e-4, ixz=3.02e-4, iyz=-5.27e-4),
)
ELBOW_LINK = Inertial(0.63307, (-0.0007, -0.0009, -0.0009), _diag(2.260e-4, 2.778e-4, 2.188e-4))
FOREARM = Inertial(0.93352, (0.0, 0.0, -0.0282), _diag(3.17e-3, 3.17e-3, 4.2e-4))  # §9 cylinder
WRIST = Inertial(0.26071 + 0.05401, (0.0, 0.0, 0.0), _diag(1.536e-4, 1.536e-4, 7.37e-5))
HAND = Inertial(0.30, (0.0, 0.0, 0.0), _diag(2.9e-4, 4.1e-4, 2.0e-4))  # §9 box
IMU = Inertial(0.01, (0.0, 0.0, 0.0), _diag(1e-6, 1e-6, 1e-6))
ROTOR = Inertial(m.ROTOR_LINK_MASS, (0.0, 0.0, 0.0), _diag(1e-7, 1e-7, 1e-7))

# Joint origins in the parent link frame, right side [m] (data sheet §2).
ORIGIN = {
    "hip_pitch": (0.0, -m.HIP_PITCH_Y, 0.0),
    "hip_roll": (0.0, -(m.HIP_ROLL_Y - m.HIP_PITCH_Y), 0.0),
    "hip_yaw": (0.0, 0.0, -m.THIGH_UPPER),
    "knee": (0.0, 0.0, -m.THIGH_LOWER),
    "ankle_roll": (0.0, 0.0, -m.SHANK),
    "ankle_pitch": (0.0, 0.0, 0.0),
    "waist_roll": (0.020282, 0.0, 0.119121),
    "waist_pitch": (0.0, 0.0, 0.0),
    "waist_yaw": (0.0, 0.0, 0.0475),
    "shoulder_pitch": (-0.014977, -0.0825, 0.157708),
    "shoulder_roll": (0.0, -0.0733, 0.0),
    "shoulder_yaw": (0.0, 0.0, -0.044808),
    "elbow": (0.015, 0.0, -0.135192),
    "forearm": (-0.015, 0.0, -0.1078),
    "wrist": (0.0, 0.0, -0.08688),
    "hand": (0.0, 0.0, -0.07),
}

# Colours (rgba) of the simple visuals.
_GREY = (0.6, 0.6, 0.65, 1.0)
_DARK = (0.25, 0.25, 0.3, 1.0)
_ORANGE = (0.9, 0.5, 0.1, 1.0)
_BLUE = (0.2, 0.4, 0.8, 1.0)


@dataclass(frozen=True)
class Visual:
    """A primitive visual: ``kind`` is "box" (size), "cylinder" (radius, length) or "sphere"."""

    kind: str
    dims: tuple[float, ...]
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = _GREY


@dataclass(frozen=True)
class Collision:
    """A collision primitive with its Drake proximity properties (``props``: tag -> value)."""

    name: str
    kind: str
    dims: tuple[float, ...]
    xyz: Vec3
    props: tuple[tuple[str, str | None], ...]


@dataclass
class Link:
    name: str
    inertial: Inertial
    visuals: list[Visual] = field(default_factory=list)
    collisions: list[Collision] = field(default_factory=list)


@dataclass(frozen=True)
class Joint:
    """A URDF joint. ``kind`` is "revolute" or "fixed"; limits in [rad], effort [N m]."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: Vec3
    axis: Vec3 = (1.0, 0.0, 0.0)
    lower: float = 0.0
    upper: float = 0.0
    effort: float = 0.0
    velocity: float = 0.0
    damping: float = 0.0


@dataclass(frozen=True)
class Actuator:
    """A transmission: joint ``joint`` driven by actuator ``name`` with implicit PD gains."""

    name: str
    joint: str
    kp: float
    kd: float


def _mirror(v: Vec3, side: str) -> Vec3:
    return (v[0], -v[1], v[2]) if side == "l" else v


def _side_fns(side: str):
    """(origin mirror, inertial mirror) functions for one side."""

    def origin(v: Vec3) -> Vec3:
        return _mirror(v, side)

    def inertial(i: Inertial) -> Inertial:
        return i.mirrored() if side == "l" else i

    return origin, inertial


def _foot_collisions(side: str) -> list[Collision]:
    r = m.SOLE_CONTACT_RADIUS
    z_sole = -(m.ANKLE_TO_SOLE - m.ANKLE_TO_FT)  # sole plane in the foot (= F/T) frame
    friction = (("drake:mu_dynamic", f"{m.FRICTION}"), ("drake:mu_static", f"{m.FRICTION}"))
    point = (
        ("drake:point_contact_stiffness", f"{POINT_CONTACT_STIFFNESS:g}"),
        ("drake:relaxation_time", f"{CONTACT_RELAXATION_TIME:g}"),
        ("drake:hunt_crossley_dissipation", f"{HUNT_CROSSLEY_DISSIPATION:g}"),
        *friction,
    )
    out = []
    corners = [
        (m.FOOT_X_MAX, m.FOOT_Y_HALF),
        (m.FOOT_X_MAX, -m.FOOT_Y_HALF),
        (m.FOOT_X_MIN, -m.FOOT_Y_HALF),
        (m.FOOT_X_MIN, m.FOOT_Y_HALF),
    ]
    for k, (x, y) in enumerate(corners):
        out.append(Collision(f"{side}_sole_corner_{k}", "sphere", (r,), (x, y, z_sole + r), point))
    pad = m.FOOT_PAD_THICKNESS
    hydro = (
        ("drake:compliant_hydroelastic", None),
        ("drake:hydroelastic_modulus", f"{m.FOOT_PAD_MODULUS:g}"),
        ("drake:mesh_resolution_hint", f"{PAD_RESOLUTION_HINT:g}"),
        ("drake:relaxation_time", f"{CONTACT_RELAXATION_TIME:g}"),
        ("drake:hunt_crossley_dissipation", f"{HUNT_CROSSLEY_DISSIPATION:g}"),
        *friction,
    )
    out.append(
        Collision(
            f"{side}_foot_pad",
            "box",
            (m.FOOT_LENGTH, m.FOOT_WIDTH, pad),
            ((m.FOOT_X_MAX + m.FOOT_X_MIN) / 2, 0.0, z_sole + pad / 2),
            hydro,
        )
    )
    return out


class _Tree:
    """Links, joints and transmissions of one variant, built in COMAN's order."""

    def __init__(self, series_elastic: bool):
        self.series_elastic = series_elastic
        self.links: list[Link] = []
        self.joints: list[Joint] = []
        self.actuators: list[Actuator] = []

    def link(self, name: str, inertial: Inertial, visuals=(), collisions=()) -> None:
        self.links.append(Link(name, inertial, list(visuals), list(collisions)))

    def fixed(self, name: str, parent: str, child: str, xyz: Vec3) -> None:
        self.joints.append(Joint(name, "fixed", parent, child, xyz))

    def actuated(self, name: str, parent: str, child: str, xyz: Vec3) -> None:
        """Add link-side joint ``name`` (SEA chain if it is series-elastic in the SEA file)."""
        spec = m.JOINT_SPECS[name]
        gains = m.JOINT_GAINS[name]
        if self.series_elastic and name in m.SEA_STIFFNESS:
            motor, rotor = name + m.MOTOR_SUFFIX, name + m.ROTOR_SUFFIX
            self.joints.append(
                Joint(
                    motor,
                    "revolute",
                    parent,
                    rotor,
                    xyz,
                    spec.axis,
                    spec.lower,
                    spec.upper,
                    spec.effort,
                    spec.velocity,
                )
            )
            self.link(rotor, ROTOR)
            lim = SEA_DEFLECTION_LIMIT
            self.joints.append(
                Joint(
                    name,
                    "revolute",
                    rotor,
                    child,
                    (0.0, 0.0, 0.0),
                    spec.axis,
                    -lim,
                    lim,
                    0.0,
                    100.0,
                    m.SEA_SPRING_DAMPING,
                )
            )
            self.actuators.append(Actuator(name, motor, gains.kp, gains.kd))
        else:
            self.joints.append(
                Joint(
                    name,
                    "revolute",
                    parent,
                    child,
                    xyz,
                    spec.axis,
                    spec.lower,
                    spec.upper,
                    spec.effort,
                    spec.velocity,
                )
            )
            self.actuators.append(Actuator(name, name, gains.kp, gains.kd))


def build_tree(variant: str) -> _Tree:
    """Describe the robot of ``variant`` ("series_elastic" or "rigid") as links and joints."""
    if variant not in VARIANT_FILES:
        raise ValueError(
            f"unknown robot variant {variant!r}; expected one of {list(VARIANT_FILES)}"
        )
    t = _Tree(series_elastic=variant == "series_elastic")
    t.link("pelvis", PELVIS, [Visual("box", (0.12, 0.20, 0.10), (-0.02, 0.0, 0.05), _DARK)])
    t.link("imu", IMU, [Visual("box", (0.03, 0.03, 0.015), rgba=_ORANGE)])
    t.fixed("imu_mount", "pelvis", "imu", tuple(m.P_PELVIS_IMU))

    for s in "lr":
        side, inert = _side_fns(s)
        t.link(f"{s}_hip_motor", inert(HIP_MOTOR), [Visual("cylinder", (0.035, 0.06), rgba=_DARK)])
        t.actuated(f"{s}_hip_pitch", "pelvis", f"{s}_hip_motor", side(ORIGIN["hip_pitch"]))
        t.link(
            f"{s}_thigh_upper",
            inert(THIGH_UPPER),
            [Visual("cylinder", (0.04, 0.10), (0.0, 0.0, -0.05))],
        )
        t.actuated(f"{s}_hip_roll", f"{s}_hip_motor", f"{s}_thigh_upper", side(ORIGIN["hip_roll"]))
        t.link(
            f"{s}_thigh_lower",
            inert(THIGH_LOWER),
            [Visual("cylinder", (0.04, 0.12), (0.0, 0.0, -0.06))],
        )
        t.actuated(f"{s}_hip_yaw", f"{s}_thigh_upper", f"{s}_thigh_lower", side(ORIGIN["hip_yaw"]))
        t.link(f"{s}_shank", inert(SHANK), [Visual("cylinder", (0.035, 0.20), (0.0, 0.0, -0.10))])
        t.actuated(f"{s}_knee", f"{s}_thigh_lower", f"{s}_shank", side(ORIGIN["knee"]))
        t.link(f"{s}_ankle_motor", inert(ANKLE_MOTOR), [Visual("sphere", (0.03,), rgba=_DARK)])
        t.actuated(f"{s}_ankle_roll", f"{s}_shank", f"{s}_ankle_motor", side(ORIGIN["ankle_roll"]))
        t.link(f"{s}_ankle", inert(ANKLE), [Visual("box", (0.06, 0.06, 0.06), (0.0, 0.0, -0.03))])
        t.actuated(
            f"{s}_ankle_pitch", f"{s}_ankle_motor", f"{s}_ankle", side(ORIGIN["ankle_pitch"])
        )
        t.link(f"{s}_ft_sensor", FT_SENSOR, [Visual("cylinder", (0.035, 0.01), rgba=_ORANGE)])
        t.fixed(f"{s}_ft_mount", f"{s}_ankle", f"{s}_ft_sensor", (0.0, 0.0, -m.ANKLE_TO_FT))
        t.link(
            f"{s}_foot",
            SOLE_PLATE,
            [Visual("box", SOLE_PLATE_SIZE, SOLE_PLATE_CENTER_IN_FT, _BLUE)],
            _foot_collisions(s),
        )
        t.fixed(f"{s}_ft_joint", f"{s}_ft_sensor", f"{s}_foot", (0.0, 0.0, 0.0))

    t.link("waist_roll_link", WAIST_ROLL_LINK, [Visual("sphere", (0.035,), rgba=_DARK)])
    t.actuated("waist_roll", "pelvis", "waist_roll_link", ORIGIN["waist_roll"])
    t.link("waist_pitch_link", WAIST_PITCH_LINK, [Visual("sphere", (0.03,), rgba=_DARK)])
    t.actuated("waist_pitch", "waist_roll_link", "waist_pitch_link", ORIGIN["waist_pitch"])
    t.link("torso", TORSO, [Visual("box", TORSO_SHELL_SIZE, TORSO_SHELL_CENTER)])
    t.actuated("waist_yaw", "waist_pitch_link", "torso", ORIGIN["waist_yaw"])

    for s in "lr":
        side, inert = _side_fns(s)
        t.link(
            f"{s}_shoulder_pitch_link",
            inert(SHOULDER_PITCH_LINK),
            [Visual("cylinder", (0.03, 0.05), rgba=_DARK)],
        )
        t.actuated(
            f"{s}_shoulder_pitch",
            "torso",
            f"{s}_shoulder_pitch_link",
            side(ORIGIN["shoulder_pitch"]),
        )
        t.link(
            f"{s}_shoulder_roll_link",
            inert(SHOULDER_ROLL_LINK),
            [Visual("sphere", (0.03,), rgba=_DARK)],
        )
        t.actuated(
            f"{s}_shoulder_roll",
            f"{s}_shoulder_pitch_link",
            f"{s}_shoulder_roll_link",
            side(ORIGIN["shoulder_roll"]),
        )
        t.link(
            f"{s}_upper_arm",
            inert(UPPER_ARM),
            [Visual("cylinder", (0.03, 0.13), (0.0, 0.0, -0.07))],
        )
        t.actuated(
            f"{s}_shoulder_yaw",
            f"{s}_shoulder_roll_link",
            f"{s}_upper_arm",
            side(ORIGIN["shoulder_yaw"]),
        )
        t.link(f"{s}_elbow_link", inert(ELBOW_LINK), [Visual("sphere", (0.03,), rgba=_DARK)])
        t.actuated(f"{s}_elbow", f"{s}_upper_arm", f"{s}_elbow_link", side(ORIGIN["elbow"]))
        t.link(
            f"{s}_forearm", inert(FOREARM), [Visual("cylinder", (0.03, 0.10), (0.0, 0.0, -0.05))]
        )
        t.fixed(f"{s}_forearm_mount", f"{s}_elbow_link", f"{s}_forearm", side(ORIGIN["forearm"]))
        t.link(f"{s}_wrist", inert(WRIST), [Visual("sphere", (0.025,), rgba=_DARK)])
        t.fixed(f"{s}_wrist_mount", f"{s}_forearm", f"{s}_wrist", side(ORIGIN["wrist"]))
        t.link(f"{s}_hand", inert(HAND), [Visual("box", (0.08, 0.04, 0.10), rgba=_ORANGE)])
        t.fixed(f"{s}_hand_mount", f"{s}_wrist", f"{s}_hand", side(ORIGIN["hand"]))
    return t


# --------------------------------------------------------------------------------------------
# Serialisation (deterministic text).
# --------------------------------------------------------------------------------------------
def _f(x: float) -> str:
    s = f"{x:.6g}"
    return "0" if s in ("-0", "0") else s


def _vec(v: Sequence[float]) -> str:
    return " ".join(_f(x) for x in v)


def _geometry(kind: str, dims: Sequence[float]) -> str:
    if kind == "box":
        return f'<box size="{_vec(dims)}"/>'
    if kind == "cylinder":
        return f'<cylinder radius="{_f(dims[0])}" length="{_f(dims[1])}"/>'
    if kind == "sphere":
        return f'<sphere radius="{_f(dims[0])}"/>'
    raise ValueError(kind)


def _link_xml(link: Link) -> list[str]:
    i = link.inertial
    ixx, iyy, izz, ixy, ixz, iyz = i.inertia
    out = [
        f'  <link name="{link.name}">',
        "    <inertial>",
        f'      <origin xyz="{_vec(i.com)}" rpy="0 0 0"/>',
        f'      <mass value="{_f(i.mass)}"/>',
        f'      <inertia ixx="{_f(ixx)}" ixy="{_f(ixy)}" ixz="{_f(ixz)}" iyy="{_f(iyy)}" '
        f'iyz="{_f(iyz)}" izz="{_f(izz)}"/>',
        "    </inertial>",
    ]
    for v in link.visuals:
        out += [
            "    <visual>",
            f'      <origin xyz="{_vec(v.xyz)}" rpy="0 0 0"/>',
            f"      <geometry>{_geometry(v.kind, v.dims)}</geometry>",
            f'      <material name=""><color rgba="{_vec(v.rgba)}"/></material>',
            "    </visual>",
        ]
    for c in link.collisions:
        out += [
            f'    <collision name="{c.name}">',
            f'      <origin xyz="{_vec(c.xyz)}" rpy="0 0 0"/>',
            f"      <geometry>{_geometry(c.kind, c.dims)}</geometry>",
            "      <drake:proximity_properties>",
        ]
        for tag, value in c.props:
            out.append(
                f"        <{tag}/>" if value is None else f'        <{tag} value="{value}"/>'
            )
        out += ["      </drake:proximity_properties>", "    </collision>"]
    out.append("  </link>")
    return out


def _joint_xml(j: Joint) -> list[str]:
    out = [
        f'  <joint name="{j.name}" type="{j.kind}">',
        f'    <parent link="{j.parent}"/>',
        f'    <child link="{j.child}"/>',
        f'    <origin xyz="{_vec(j.xyz)}" rpy="0 0 0"/>',
    ]
    if j.kind == "revolute":
        out += [
            f'    <axis xyz="{_vec(j.axis)}"/>',
            f'    <limit lower="{_f(j.lower)}" upper="{_f(j.upper)}" effort="{_f(j.effort)}" '
            f'velocity="{_f(j.velocity)}"/>',
            f'    <dynamics damping="{_f(j.damping)}"/>',
        ]
    out.append("  </joint>")
    return out


def _transmission_xml(a: Actuator) -> list[str]:
    return [
        f'  <transmission name="{a.name}_transmission">',
        "    <type>transmission_interface/SimpleTransmission</type>",
        f'    <joint name="{a.joint}"/>',
        f'    <actuator name="{a.name}">',
        f'      <drake:controller_gains p="{_f(a.kp)}" d="{_f(a.kd)}"/>',
        f'      <drake:rotor_inertia value="{_f(m.ROTOR_INERTIA)}"/>',
        f'      <drake:gear_ratio value="{_f(m.GEAR_RATIO)}"/>',
        "    </actuator>",
        "  </transmission>",
    ]


def generate_urdf(variant: str) -> str:
    """URDF text of ``variant`` ("series_elastic" or "rigid"), deterministic.

    Raises:
        ValueError: for an unknown variant.
    """
    t = build_tree(variant)
    title = "series-elastic" if t.series_elastic else "rigid (no springs)"
    lines = [
        '<?xml version="1.0"?>',
        "<!-- Generated by slopebal_drake/robot/urdf_writer.py from the data sheet's numbers;"
        " do not edit. -->",
        f"<!-- COMAN-like humanoid, {title} variant. Units: m, kg, rad, N m. -->",
        '<robot name="coman_like" xmlns:drake="http://drake.mit.edu">',
    ]
    for link in t.links:
        lines += _link_xml(link)
    for j in t.joints:
        lines += _joint_xml(j)
    for a in t.actuators:
        lines += _transmission_xml(a)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def write_urdfs(out_dir: Path | None = None) -> list[Path]:
    """Write both variants into ``out_dir`` (default: the models folder); return the paths."""
    out_dir = Path(out_dir) if out_dir is not None else models_dir()
    paths = []
    for variant, name in VARIANT_FILES.items():
        p = out_dir / name
        p.write_text(generate_urdf(variant))
        paths.append(p)
    return paths


def total_mass(variant: str = "rigid") -> float:
    """Sum of link masses of ``variant`` [kg] (no Drake involved)."""
    return float(sum(link.inertial.mass for link in build_tree(variant).links))


if __name__ == "__main__":  # pragma: no cover
    for path in write_urdfs():
        print(f"wrote {path}")
    print(f"total mass {total_mass():.3f} kg (rigid), {total_mass('series_elastic'):.3f} kg (SEA)")

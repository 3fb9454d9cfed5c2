"""The actuated tilting board and its commanded tilt profiles.

The board is a rigid plate on two revolute joints: the outer ``board_roll`` about the world x axis
and the inner ``board_pitch`` about the (rolled) y axis, both axes through the world origin, which
is the point of the board's top surface under the robot's base-frame origin. Board angles are
``[roll, pitch]`` [rad]; the board's orientation is ``R_WBoard = Rx(roll) Ry(pitch)``. A positive
pitch lowers the front (+x) edge; a positive roll lowers the right (-y) edge.

Both joints are driven by stiff implicit PD (SAP) that follows the desired state
``[roll, pitch, roll_dot, pitch_dot]`` of a :class:`BoardProfileSource`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Box, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction
from pydrake.multibody.tree import PdControllerGains, RevoluteJoint, SpatialInertia, UnitInertia
from pydrake.systems.framework import BasicVector, LeafSystem

BOARD_INSTANCE = "board"
BOARD_JOINTS = ("board_roll", "board_pitch")  # actuator names are the same
BOARD_BODY = "board"
BOARD_GIMBAL_BODY = "board_gimbal"


@dataclass(frozen=True)
class BoardParams:
    """Physical board and its drive.

    Attributes:
        size: plate size (x, y, z) [m]; the top surface is the board frame's z = 0 plane.
        mass: plate mass [kg].
        gimbal_mass: mass of the intermediate (roll) frame [kg].
        kp: PD stiffness of both drives [N m/rad].
        kd: PD damping of both drives [N m s/rad].
        effort_limit: drive torque limit [N m].
        friction: Coulomb friction of the top surface [-].
        point_stiffness: point-contact stiffness of the plate [N/m] (nearly rigid).
        relaxation_time: SAP dissipation time constant [s].
    """

    size: tuple[float, float, float] = (0.8, 0.8, 0.04)
    mass: float = 10.0
    gimbal_mass: float = 2.0
    kp: float = 2.0e5
    kd: float = 4.0e3
    effort_limit: float = 5.0e3
    friction: float = 1.0
    point_stiffness: float = 1.0e8
    relaxation_time: float = 0.01


def board_friction_for_contact(mu_contact: float, mu_sole: float) -> float:
    """The board surface's Coulomb coefficient that gives the sole-board contact ``mu_contact``.

    Drake combines the coefficients of two touching geometries as ``2 mu_a mu_b / (mu_a +
    mu_b)`` (the harmonic mean; MultibodyPlant's contact documentation), so the soles' own
    ``mu_sole`` (set in the URDF) and this board value give ``mu_contact``.  Solving for the
    board's: ``mu_contact mu_sole / (2 mu_sole - mu_contact)``, which needs
    ``0 < mu_contact < 2 mu_sole``.

    Raises:
        ValueError: ``mu_contact`` outside ``(0, 2 mu_sole)``.
    """
    if not 0.0 < mu_contact < 2.0 * mu_sole:
        raise ValueError(f"the sole-board friction must be in (0, {2.0 * mu_sole:g}) for soles "
                         f"of friction {mu_sole:g} (got {mu_contact})")
    return mu_contact * mu_sole / (2.0 * mu_sole - mu_contact)


@dataclass(frozen=True)
class Sinusoid:
    """One sinusoid ``amplitude * sin(2 pi t / period + phase)``.

    Attributes:
        amplitude: [rad].
        period: [s], > 0.
        phase: [rad].
    """

    amplitude: float
    period: float
    phase: float = 0.0


@dataclass(frozen=True)
class AxisProfile:
    """Commanded angle of one board axis before the ramp-in.

    ``angle(t) = offset + sum_i sinusoid_i(t) + ramp(t)``, where ``ramp`` goes from 0 to
    ``ramp_to`` at ``ramp_rate`` (with smoothed corners).

    Attributes:
        offset: constant angle [rad].
        sinusoids: sum of sinusoids.
        ramp_to: final angle of the ramp [rad] (0: no ramp).
        ramp_rate: ramp speed [rad/s], > 0 when ``ramp_to`` != 0.
    """

    offset: float = 0.0
    sinusoids: tuple[Sinusoid, ...] = ()
    ramp_to: float = 0.0
    ramp_rate: float = 0.0


@dataclass(frozen=True)
class BoardProfile:
    """Commanded board motion ``[roll, pitch]``.

    The offset and sinusoids are multiplied by a smooth (quintic) ramp-in from 0 to 1 over
    ``ramp_in`` seconds starting at ``start``; a ramp starts at ``start`` too, and its rate rises
    and falls smoothly (cubic) over ``ramp_in`` seconds at each end.

    Attributes:
        roll: x-axis profile.
        pitch: y-axis profile.
        start: time the motion starts [s].
        ramp_in: ramp-in duration [s], >= 0.
        hold: constant ``[roll, pitch]`` [rad] added at every time, not ramped in: a board
            already standing tilted when the motion starts (the full robot's analysis on a
            slope).
    """

    roll: AxisProfile = field(default_factory=AxisProfile)
    pitch: AxisProfile = field(default_factory=AxisProfile)
    start: float = 0.0
    ramp_in: float = 1.0
    hold: tuple[float, float] = (0.0, 0.0)

    def still_from(self) -> float:
        """The time [s] from which the commanded board stands still (its angles constant):
        the end of the ramp-in for a constant offset, of the last ramp (``|ramp_to| /
        ramp_rate`` plus one smoothed corner, :func:`_ramp_phases`), or ``-inf`` for a board
        that never moves; ``inf`` with any sinusoid of non-zero amplitude."""
        t = -math.inf
        for ax in (self.roll, self.pitch):
            if any(sn.amplitude != 0.0 for sn in ax.sinusoids):
                return math.inf
            if ax.offset != 0.0:
                t = max(t, self.start + self.ramp_in)
            if ax.ramp_to != 0.0:
                corner, cruise = _ramp_phases(ax, self.ramp_in)
                t = max(t, self.start + 2.0 * corner + cruise)
        return t

    @staticmethod
    def flat() -> BoardProfile:
        """The board held level."""
        return BoardProfile()

    @staticmethod
    def static(roll: float = 0.0, pitch: float = 0.0) -> BoardProfile:
        """Constant angles [rad] from t = 0 (no ramp-in: set the initial board angles too)."""
        return BoardProfile(AxisProfile(offset=roll), AxisProfile(offset=pitch), ramp_in=0.0)

    @staticmethod
    def sinusoid(
        axis: str,
        amplitude: float,
        period: float,
        phase: float = 0.0,
        offset: float = 0.0,
        ramp_in: float = 1.0,
        start: float = 0.0,
    ) -> BoardProfile:
        """A single sinusoid plus offset on ``axis`` ("roll" or "pitch"); angles in [rad]."""
        ax = AxisProfile(offset=offset, sinusoids=(Sinusoid(amplitude, period, phase),))
        return _on_axis(axis, ax, ramp_in=ramp_in, start=start)

    @staticmethod
    def ramp(axis: str, angle: float, rate: float, ramp_in: float = 0.5, start: float = 0.0):
        """Ramp ``axis`` to ``angle`` [rad] at ``rate`` [rad/s]."""
        return _on_axis(
            axis, AxisProfile(ramp_to=angle, ramp_rate=rate), ramp_in=ramp_in, start=start
        )

    @staticmethod
    def paper_experiment_ii(ramp_in: float = 1.0, start: float = 0.0) -> BoardProfile:
        """Experiment II: pitch from 0 to -14 deg and back, period 2.8 s (leans the robot back).

        ``pitch(t) = -7 deg + 7 deg cos(2 pi t / 2.8)``, i.e. 14 deg peak to peak.
        """
        a = math.radians(7.0)
        return BoardProfile.sinusoid("pitch", a, 2.8, math.pi / 2, -a, ramp_in, start)


def _on_axis(axis: str, ax: AxisProfile, ramp_in: float, start: float) -> BoardProfile:
    if axis == "roll":
        return BoardProfile(roll=ax, ramp_in=ramp_in, start=start)
    if axis == "pitch":
        return BoardProfile(pitch=ax, ramp_in=ramp_in, start=start)
    raise ValueError(f"unknown board axis {axis!r}; expected 'roll' or 'pitch'")


def _smoothstep5(x: float) -> tuple[float, float]:
    """Quintic 0->1 on [0, 1] with zero 1st/2nd derivatives at both ends: (s, ds/dx)."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    return x**3 * (10 - 15 * x + 6 * x * x), 30 * x * x * (1 - x) ** 2


def _ramp_phases(ax: AxisProfile, blend: float) -> tuple[float, float]:
    """``(corner, cruise)`` durations [s] of ``ax``'s ramp: each smoothed corner lasts
    ``min(blend, |ramp_to| / ramp_rate)`` (shortened for short ramps), the cruise at full rate
    the rest of ``|ramp_to| / ramp_rate``, so that the distance is ``rate (corner + cruise)``
    and the ramp ends ``2 corner + cruise`` after it starts."""
    if ax.ramp_rate <= 0.0:
        raise ValueError("ramp_rate must be > 0 for a ramp")
    duration = abs(ax.ramp_to) / ax.ramp_rate
    corner = min(blend, duration)
    return corner, duration - corner


def _ramp(ax: AxisProfile, tau: float, blend: float) -> tuple[float, float]:
    """Position and rate of the smoothed ramp at time ``tau`` after it starts."""
    if ax.ramp_to == 0.0 or tau <= 0.0:
        return 0.0, 0.0
    dist, r = abs(ax.ramp_to), ax.ramp_rate
    sign = math.copysign(1.0, ax.ramp_to)
    tb, tc = _ramp_phases(ax, blend)  # corner and cruise durations

    # velocity: r * h(tau/tb) up, cruise r, then down; h(x) = 3x^2 - 2x^3, H(x) = x^3 - x^4/2
    def h(x):
        return 3 * x * x - 2 * x**3

    def H(x):
        return x**3 - x**4 / 2

    if tb == 0.0:
        p = min(r * tau, dist)
        return sign * p, sign * (r if tau < dist / r else 0.0)
    if tau < tb:
        x = tau / tb
        return sign * r * tb * H(x), sign * r * h(x)
    if tau < tb + tc:
        return sign * (r * tb / 2 + r * (tau - tb)), sign * r
    if tau < 2 * tb + tc:
        x = (tau - tb - tc) / tb
        p = r * tb / 2 + r * tc + r * tb * (x - H(x))
        return sign * p, sign * r * (1 - h(x))
    return ax.ramp_to, 0.0


def evaluate_profile(profile: BoardProfile, t: float) -> np.ndarray:
    """Desired board state ``[roll, pitch, roll_dot, pitch_dot]`` at time ``t`` [rad, rad/s]."""
    tau = t - profile.start
    if profile.ramp_in > 0.0:
        s, ds = _smoothstep5(tau / profile.ramp_in)
        ds /= profile.ramp_in
    else:
        s, ds = (1.0, 0.0) if tau >= 0.0 else (0.0, 0.0)
    out = np.zeros(4)
    for i, ax in enumerate((profile.roll, profile.pitch)):
        base, dbase = ax.offset, 0.0
        for sn in ax.sinusoids:
            w = 2 * math.pi / sn.period
            base += sn.amplitude * math.sin(w * max(tau, 0.0) + sn.phase)
            dbase += sn.amplitude * w * math.cos(w * max(tau, 0.0) + sn.phase)
        p, dp = _ramp(ax, tau, profile.ramp_in)
        out[i] = s * base + p + profile.hold[i]
        out[2 + i] = ds * base + s * dbase + dp
    return out


class BoardProfileSource(LeafSystem):
    """Desired state of the board drives from a :class:`BoardProfile` (analytic, exact rates).

    .. pydrake_system::

        name: BoardProfileSource
        output_ports:
        - desired_state

    Output ``desired_state`` (4): ``[roll, pitch, roll_dot, pitch_dot]`` [rad, rad/s], the layout
    of the plant's desired-state input port of the board instance (actuators roll, pitch).
    """

    def __init__(self, profile: BoardProfile):
        super().__init__()
        self._profile = profile
        self.DeclareVectorOutputPort(
            "desired_state", BasicVector(4), self._calc, prerequisites_of_calc={self.time_ticket()}
        )

    @property
    def profile(self) -> BoardProfile:
        """The commanded profile."""
        return self._profile

    def _calc(self, context, output):
        output.SetFromVector(evaluate_profile(self._profile, context.get_time()))


def board_rotation(roll: float, pitch: float) -> np.ndarray:
    """``R_WBoard = Rx(roll) Ry(pitch)`` as a 3x3 array."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return Rx @ Ry


def add_board(plant, params: BoardParams = BoardParams(), initial_angles=(0.0, 0.0)):
    """Add the tilting board to ``plant`` (before Finalize) in its own model instance.

    Registers the plate's collision geometry (rigid hydroelastic and point-contact properties)
    and visual geometry if the plant has a SceneGraph.

    Args:
        plant: the MultibodyPlant.
        params: board parameters.
        initial_angles: default ``[roll, pitch]`` [rad].

    Returns:
        The board's ModelInstanceIndex.
    """
    from pydrake.geometry import AddContactMaterial, AddRigidHydroelasticProperties

    instance = plant.AddModelInstance(BOARD_INSTANCE)
    sx, sy, sz = params.size
    plate_inertia = SpatialInertia(
        params.mass,
        [0.0, 0.0, -sz / 2],
        UnitInertia.SolidBox(sx, sy, sz).ShiftFromCenterOfMass([0.0, 0.0, sz / 2]),
    )
    gimbal = plant.AddRigidBody(
        BOARD_GIMBAL_BODY,
        instance,
        SpatialInertia.SolidSphereWithMass(params.gimbal_mass, 0.05),
    )
    board = plant.AddRigidBody(BOARD_BODY, instance, plate_inertia)
    roll = plant.AddJoint(
        RevoluteJoint(BOARD_JOINTS[0], plant.world_frame(), gimbal.body_frame(), [1.0, 0.0, 0.0])
    )
    pitch = plant.AddJoint(
        RevoluteJoint(BOARD_JOINTS[1], gimbal.body_frame(), board.body_frame(), [0.0, 1.0, 0.0])
    )
    for joint, angle in zip((roll, pitch), initial_angles, strict=True):
        joint.set_default_angle(angle)
        act = plant.AddJointActuator(joint.name(), joint, params.effort_limit)
        act.set_controller_gains(PdControllerGains(p=params.kp, d=params.kd))
    if plant.geometry_source_is_registered():
        X = RigidTransform([0.0, 0.0, -sz / 2])
        props = ProximityProperties()
        AddContactMaterial(
            dissipation=5.0,
            point_stiffness=params.point_stiffness,
            friction=CoulombFriction(params.friction, params.friction),
            properties=props,
        )
        props.AddProperty("material", "relaxation_time", params.relaxation_time)
        AddRigidHydroelasticProperties(0.05, props)
        plant.RegisterCollisionGeometry(board, X, Box(sx, sy, sz), "board_top", props)
        plant.RegisterVisualGeometry(
            board, X, Box(sx, sy, sz), "board_visual", [0.55, 0.45, 0.35, 1.0]
        )
    return instance

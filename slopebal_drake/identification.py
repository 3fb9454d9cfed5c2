"""Identification of the COM-level stiffness ``K_s`` on the simulated robot (paper ref. [14]).

The paper's 1-DOF model of the robot about the base frame ``B``'s origin, per axis::

    I q'' = tau_ext + m g l sin(q) + K_s (theta_d - q)

with ``q`` the COM's angle about B's origin (``q^y = atan2(x, z)``, ``q^x = atan2(-y, z)`` of the
COM in ``B``, the signs of ``docs/design.md``), ``theta_d`` the reference fixed by the joint
references, and ``tau_ext`` a known external torque about B's origin.  At rest::

    tau_ext + m g l sin(q) = K_s q - K_s theta_d

so a least-squares line through the points ``(q, tau_ext + m g l sin q)`` gives ``K_s`` as its
slope (and ``theta_d``); equivalently ``K_s = d tau_ext / dq + m g l cos q``.

Procedure (:func:`identify_K_s`): the robot of :func:`~slopebal_drake.robot.plant.
build_robot_on_board` (series-elastic or rigid URDF, point contact, flat board) holds the
nominal posture with its joint PDs (``add_posture_hold``); a horizontal force, ramped in and then
held, pushes the pelvis at the point where the nominal whole-body COM is (height ``~0.53`` m above
the soles), along ``+x`` for the sagittal axis ``y`` and along ``-y`` for the lateral axis ``x``,
so a positive force gives a positive torque and a positive ``q``; a few magnitudes of both signs
and zero.  After it settles, ``q`` (ground-truth COM and ``B`` from the foot poses,
:func:`~slopebal_drake.robot.model.base_frame_from_feet`, as ``GroundTruth`` does) and
``tau_ext = ((p_Q - p_Bo) x F)`` in ``B`` are averaged over a short window.

Choices:

- ``m`` is the whole robot's mass and ``l = |p_BCom|`` at zero force, the COM of the whole robot
  (every body): the same pendulum as :class:`~slopebal_drake.systems.DiscreteAdmittance`'s ``m``,
  ``l`` and as the COM that :class:`~slopebal_drake.systems.com_inverse_kinematics.
  ComInverseKinematics` places.
- ``q`` is measured about the base frame from the *feet* (it excludes the feet's tilt on the
  compliant contact, which the estimator reads as terrain); the COM angle about the board frame
  is fitted as well and reported as ``K_s_board``.
- During the identification the leg joints get extra damping
  (``KsIdentificationConfig.leg_damping``) so the sway dies out quickly; damping does not change
  a static equilibrium.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from slopebal_drake.robot import model as m
from slopebal_drake.robot.plant import (
    PlantConfig,
    add_posture_hold,
    build_robot_on_board,
)

AXES = ("x", "y")  # two-axis values are [x (lateral), y (sagittal)]


@dataclass(frozen=True)
class KsIdentificationConfig:
    """Options of :func:`identify_K_s`.

    Attributes:
        forces_x: signed push magnitudes [N] for the lateral axis x (zero is added); a positive
            force pushes along ``-y`` (positive ``tau_x``, positive ``q^x``).
        forces_y: the same for the sagittal axis y; a positive force pushes along ``+x``
            (positive ``tau_y``).  Kept below about 11 N m so that the COP stays well inside
            the feet (the robot stands with its COM 5 cm ahead of B's origin).
        ramp_time: the force ramps linearly to its value over this time [s].
        hold_time: then it is held this long before averaging [s].
        average_time: averaging window at the end [s].
        sample_period: sampling period in the window [s].
        leg_damping: damping added to the 12 link-side leg joints during the test (the springs
            of the series-elastic robot) [N m s/rad]; it makes the sway about critically damped
            (settled within 0.1 % of the deflection 0.7 s after the ramp; 30 N m s/rad leaves a
            1 Hz oscillation with a damping ratio of about 0.15) and does not change the static
            equilibrium.
        push_height: height of the push point above the soles at the nominal pose [m]; None:
            the nominal whole-body COM (the point is fixed on the pelvis, under/over it).
        contact: "point" or "hydroelastic".
        time_step: plant period [s].
        spring_scale: the series-elastic springs' stiffness multipliers
            (:class:`~slopebal_drake.robot.model.SpringScale`), for the ``K_s`` of eq. (12) on
            a robot with scaled springs (scenario ``spring_scale``).
    """

    forces_x: tuple[float, ...] = (-30.0, -15.0, 15.0, 30.0)
    forces_y: tuple[float, ...] = (-20.0, -10.0, 10.0, 20.0)
    ramp_time: float = 0.3
    hold_time: float = 0.9
    average_time: float = 0.1
    sample_period: float = 0.01
    leg_damping: float = 80.0
    push_height: float | None = None
    contact: str = "point"
    time_step: float = 1e-3
    spring_scale: m.SpringScale = m.SpringScale()

    def __post_init__(self):
        for name in ("forces_x", "forces_y"):
            forces = tuple(float(f) for f in getattr(self, name))
            if len(forces) < 2 or not all(math.isfinite(f) and f != 0.0 for f in forces):
                raise ValueError(
                    f"KsIdentificationConfig.{name} must be at least two non-zero numbers "
                    f"(got {forces})"
                )
            object.__setattr__(self, name, forces)
        for name in ("ramp_time", "hold_time", "average_time", "sample_period", "time_step"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"KsIdentificationConfig.{name} must be > 0 (got {v!r})")
        if not self.leg_damping >= 0.0:
            raise ValueError("KsIdentificationConfig.leg_damping must be >= 0")


@dataclass(frozen=True)
class AxisFit:
    """Points and line fit of one axis.

    Attributes:
        axis: "x" (lateral, about B's x) or "y" (sagittal, about B's y).
        force: push force per point [N] (0 first).
        tau_ext: external torque about B's origin, in B, per point [N m].
        q: COM angle about B's origin (B from the feet) per point [rad].
        q_board: COM angle about the board frame's origin, per point [rad].
        tau_gravity: measured gravity torque about B's origin, ``m g`` times the COM's
            horizontal lever in B, per point [N m].
        drift: |dq/dt| over the averaging window per point [rad/s] (settling check).
        K_s: slope of ``tau_ext + m g l sin q`` vs ``q`` [N m/rad] (the identified value).
        theta_d: the fit's ``theta_d`` [rad].
        dtau_dq: slope of ``tau_ext`` vs ``q`` [N m/rad] (``K_s - m g l`` near upright).
        residual_rms: RMS residual of the ``K_s`` fit [N m].
        residual_max: largest |residual| [N m].
        K_s_gravity_measured: slope of ``tau_ext + tau_gravity`` vs ``q`` [N m/rad] (no
            pendulum approximation of the gravity torque).
        K_s_board: ``K_s`` fitted on ``q_board`` [N m/rad] (includes the contact compliance).
    """

    axis: str
    force: np.ndarray
    tau_ext: np.ndarray
    q: np.ndarray
    q_board: np.ndarray
    tau_gravity: np.ndarray
    drift: np.ndarray
    K_s: float
    theta_d: float
    dtau_dq: float
    residual_rms: float
    residual_max: float
    K_s_gravity_measured: float
    K_s_board: float


@dataclass(frozen=True)
class KsIdentification:
    """Result of :func:`identify_K_s` for one robot variant.

    Attributes:
        variant: "series_elastic" or "rigid".
        K_s: ``(x, y)`` identified COM-level stiffness [N m/rad].
        m: whole-robot mass used in the model [kg].
        l: ``|p_BCom|`` at zero force [m].
        g: gravity [m/s^2].
        push_height: push point height above the soles at the nominal pose [m].
        fits: ``{"x": AxisFit, "y": AxisFit}``.
        wall_time: wall-clock time of the identification [s].
    """

    variant: str
    K_s: tuple[float, float]
    m: float
    l: float
    g: float
    push_height: float
    fits: dict
    wall_time: float


def _line_fit(q, y):
    """Least-squares ``y = a q + b``; returns (a, b, residuals)."""
    A = np.column_stack([q, np.ones_like(q)])
    (a, b), *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(a), float(b), y - (a * q + b)


class _Rig:
    """The robot-on-board diagram with a settable push on the pelvis."""

    def __init__(self, variant: str, config: KsIdentificationConfig):
        builder = DiagramBuilder()
        plant_config = PlantConfig(
            variant=variant, contact=config.contact, time_step=config.time_step,
            spring_scale=config.spring_scale,
        )
        self.handles = build_robot_on_board(builder, plant_config)
        add_posture_hold(builder, self.handles)
        self.diagram = builder.Build()
        h = self.handles
        self.plant, self.robot = h.plant, h.robot
        self.pelvis = self.plant.GetBodyByName(m.PELVIS_BODY, self.robot)
        self.feet = [self.plant.GetBodyByName(n, self.robot) for n in m.FOOT_BODIES]
        self.board_body = self.plant.GetBodyByName("board", h.board)
        self.config = config
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.default_context = self.diagram.CreateDefaultContext()
        self.mass = float(self.plant.CalcTotalMass(self.plant.CreateDefaultContext(), [self.robot]))
        # Push point: fixed on the pelvis, at the nominal whole-body COM (or at push_height).
        pc = self.plant.GetMyContextFromRoot(self.default_context)
        X_WB = m.base_frame_from_feet(*[self.plant.EvalBodyPoseInWorld(pc, b) for b in self.feet])
        p_BCom = X_WB.inverse().multiply(
            self.plant.CalcCenterOfMassPositionInWorld(pc, [self.robot])
        )
        p_BQ = p_BCom.copy()
        if config.push_height is not None:
            p_BQ[2] = config.push_height
        X_WP = self.plant.EvalBodyPoseInWorld(pc, self.pelvis)
        self.p_PQ = X_WP.inverse().multiply(X_WB.multiply(p_BQ))
        self.push_height = float(p_BQ[2])

    def _plant_context(self):
        return self.plant.GetMyMutableContextFromRoot(self.context)

    def _set_force(self, f_W):
        push = ExternallyAppliedSpatialForce()
        push.body_index = self.pelvis.index()
        push.p_BoBq_B = self.p_PQ
        push.F_Bq_W = SpatialForce(np.zeros(3), np.asarray(f_W, dtype=float))
        self.plant.get_applied_spatial_force_input_port().FixValue(self._plant_context(), [push])

    def _measure(self, f_W):
        """(tau_ext in B (3), p_BCom (3), p_board_Com (3)) at the current state."""
        plant, pc = self.plant, self._plant_context()
        X_WB = m.base_frame_from_feet(*[plant.EvalBodyPoseInWorld(pc, b) for b in self.feet])
        X_WBoard = plant.EvalBodyPoseInWorld(pc, self.board_body)
        p_WCom = plant.CalcCenterOfMassPositionInWorld(pc, [self.robot])
        p_WQ = plant.EvalBodyPoseInWorld(pc, self.pelvis).multiply(self.p_PQ)
        tau_W = np.cross(p_WQ - X_WB.translation(), f_W)
        tau_B = X_WB.rotation().inverse().multiply(tau_W)
        return tau_B, X_WB.inverse().multiply(p_WCom), X_WBoard.inverse().multiply(p_WCom)

    def run(self, f_W):
        """Ramp, hold and average one push.

        Returns:
            (tau_B, p_BCom, p_board_Com) averaged over the window, the first and last
            p_BCom of the window, and the window length [s].
        """
        cfg = self.config
        self.context.SetTimeStateAndParametersFrom(self.default_context)
        pc = self._plant_context()
        for name in m.JOINT_NAMES[:12]:  # the legs
            self.plant.GetJointByName(name, self.robot).SetDamping(pc, cfg.leg_damping)
        f_W = np.asarray(f_W, dtype=float)
        self._set_force(np.zeros(3))
        self.simulator.Initialize()
        n_ramp = max(1, int(round(cfg.ramp_time / 0.01)))
        for k in range(1, n_ramp + 1):
            self._set_force(f_W * k / n_ramp)
            self.simulator.AdvanceTo(cfg.ramp_time * k / n_ramp)
        self.simulator.AdvanceTo(cfg.ramp_time + cfg.hold_time)
        samples = []
        n = max(2, int(round(cfg.average_time / cfg.sample_period)) + 1)
        t0 = self.context.get_time()
        for k in range(n):
            self.simulator.AdvanceTo(t0 + k * cfg.sample_period)
            samples.append(self._measure(f_W))
        tau = np.mean([s[0] for s in samples], axis=0)
        p_B = np.mean([s[1] for s in samples], axis=0)
        p_board = np.mean([s[2] for s in samples], axis=0)
        ends = [samples[0][1], samples[-1][1]]
        return tau, p_B, p_board, ends, (n - 1) * cfg.sample_period


def _com_angles(p):
    """[q^x, q^y] [rad] of a COM position p: q^x = atan2(-y, z), q^y = atan2(x, z)."""
    return np.array([math.atan2(-p[1], p[2]), math.atan2(p[0], p[2])])


def identify_K_s(
    variant: str = "series_elastic", config: KsIdentificationConfig | None = None
) -> KsIdentification:
    """Identify ``K_s`` ``(x, y)`` [N m/rad] of a simulated robot variant, see module docstring.

    Args:
        variant: "series_elastic" or "rigid".
        config: :class:`KsIdentificationConfig`.

    Returns:
        :class:`KsIdentification` with the points, fits and residuals.
    """
    config = KsIdentificationConfig() if config is None else config
    if variant not in m.VARIANTS:
        raise ValueError(f"variant must be one of {m.VARIANTS} (got {variant!r})")
    start = time.perf_counter()
    rig = _Rig(variant, config)
    g = float(np.linalg.norm(rig.plant.gravity_field().gravity_vector()))
    zero = rig.run(np.zeros(3))
    l = float(np.linalg.norm(zero[1]))
    mgl = rig.mass * g * l
    fits = {}
    for i, axis in enumerate(AXES):
        direction = np.array([0.0, -1.0, 0.0]) if axis == "x" else np.array([1.0, 0.0, 0.0])
        pushes = config.forces_x if axis == "x" else config.forces_y
        forces = np.array((0.0,) + pushes)
        runs = [zero] + [rig.run(f * direction) for f in pushes]
        tau = np.array([r[0][i] for r in runs])
        q = np.array([_com_angles(r[1])[i] for r in runs])
        q_board = np.array([_com_angles(r[2])[i] for r in runs])
        lever = np.array([r[1][0] if axis == "y" else -r[1][1] for r in runs])
        tau_g = rig.mass * g * lever
        drift = np.array(
            [abs(_com_angles(r[3][1])[i] - _com_angles(r[3][0])[i]) / r[4] for r in runs]
        )
        K_s, b, res = _line_fit(q, tau + mgl * np.sin(q))
        dtau_dq, _, _ = _line_fit(q, tau)
        K_s_gm, _, _ = _line_fit(q, tau + tau_g)
        K_s_board, _, _ = _line_fit(q_board, tau + mgl * np.sin(q_board))
        fits[axis] = AxisFit(
            axis=axis,
            force=forces,
            tau_ext=tau,
            q=q,
            q_board=q_board,
            tau_gravity=tau_g,
            drift=drift,
            K_s=K_s,
            theta_d=-b / K_s,
            dtau_dq=dtau_dq,
            residual_rms=float(np.sqrt(np.mean(res**2))),
            residual_max=float(np.max(np.abs(res))),
            K_s_gravity_measured=K_s_gm,
            K_s_board=K_s_board,
        )
    return KsIdentification(
        variant=variant,
        K_s=(fits["x"].K_s, fits["y"].K_s),
        m=rig.mass,
        l=l,
        g=g,
        push_height=rig.push_height,
        fits=fits,
        wall_time=time.perf_counter() - start,
    )


def identify_all(config: KsIdentificationConfig | None = None) -> dict[str, KsIdentification]:
    """:func:`identify_K_s` for every robot variant, keyed by variant name."""
    return {v: identify_K_s(v, config) for v in m.VARIANTS}


def summary(result: KsIdentification) -> str:
    """A few lines describing ``result`` (values, residuals, settling)."""
    lines = [
        f"{result.variant}: K_s = [x {result.K_s[0]:.1f}, y {result.K_s[1]:.1f}] N m/rad "
        f"(m = {result.m:.3f} kg, l = {result.l:.4f} m, "
        f"m g l = {result.m * result.g * result.l:.1f} N m, push at {result.push_height:.3f} m, "
        f"{result.wall_time:.1f} s wall)"
    ]
    for axis in AXES:
        f = result.fits[axis]
        lines.append(
            f"  {axis}: dtau/dq {f.dtau_dq:.1f}, residual rms {f.residual_rms:.3g} max "
            f"{f.residual_max:.3g} N m, K_s with measured gravity {f.K_s_gravity_measured:.1f}, "
            f"about the board {f.K_s_board:.1f}; q in [{f.q.min():.4f}, {f.q.max():.4f}] rad, "
            f"max drift {f.drift.max():.2g} rad/s"
        )
    return "\n".join(lines)


__all__ = [
    "AxisFit",
    "KsIdentification",
    "KsIdentificationConfig",
    "identify_K_s",
    "identify_all",
    "summary",
]

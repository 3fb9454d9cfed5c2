"""The whole experiment as one Drake diagram: plant, sensors, controller, extra bodies, loggers.

:func:`build_diagram` wires, in one ``DiagramBuilder``:

- the ``MultibodyPlant`` with the robot, the tilting board and the experiment's extra bodies
  (the impact pendulum of Experiment I, the tray and bottle of Experiment III), and the board's
  profile source (:func:`slopebal_drake.robot.plant.build_robot_on_board`);
- the sensors (F/T, IMU, encoders) and the evaluation-only ground truth
  (:func:`slopebal_drake.sensors.add_sensors`) plus an :class:`EvaluationMonitor`;
- the controller sub-diagram (:func:`slopebal_drake.controller.build_controller`), whose only
  inputs are the sensors' outputs and whose output drives the robot's motor-side PDs; between
  them a :class:`~slopebal_drake.systems.sensor_delay.SensorDelay` (``sensors.latency_s``) and
  a :class:`~slopebal_drake.sensors.faults.SensorFaultInjector` (``faults:``) when the scenario
  has them, and the controller's fault monitors switched on;
- vector loggers of the controller's signals and of the ground truth, at ``log_period``.

The whole diagram is simulated as one system (:mod:`slopebal_drake.run`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Box, ProximityProperties
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import CoulombFriction
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem, System
from pydrake.systems.primitives import LogVectorOutput

from slopebal_drake import faults, props
from slopebal_drake.controller import (
    BASELINE_MODES,
    Controller,
    ControllerParams,
    build_controller,
)
from slopebal_drake.replay import ReplayRecorder, add_replay_recorder
from slopebal_drake.robot import model as m
from slopebal_drake.robot.board import (
    BOARD_BODY,
    AxisProfile,
    BoardParams,
    BoardProfile,
    Sinusoid,
    board_friction_for_contact,
)
from slopebal_drake.robot.plant import PlantConfig, RobotOnBoard, build_robot_on_board
from slopebal_drake.robot.urdf_writer import TORSO_SHELL_CENTER, TORSO_SHELL_SIZE
from slopebal_drake.scenario import Scenario, ScenarioError
from slopebal_drake.sensors import SensorConfig, Sensors, add_sensors
from slopebal_drake.sensors.ground_truth import SUMMARY_FIELDS
from slopebal_drake.sensors.noise import SensorNoise
from slopebal_drake.systems.attitude_compensator import CompensatorParams
from slopebal_drake.systems.com_inverse_kinematics import (
    ComIkParams,
    ComIkProgram,
    solve_com_posture,
)
from slopebal_drake.systems.discrete_admittance import AdmittanceParams
from slopebal_drake.systems.foot_force_torque_resultant import FootForceTorqueParams
from slopebal_drake.systems.inclination_filter import FilterParams
from slopebal_drake.systems.logic_terrain_estimator import EstimatorParams
from slopebal_drake.systems.spring_sag_compensator import SagCompensatorParams

TORSO_BODY = "torso"
# The tray on the waist, in the pelvis frame: in front of the torso, 0.11 m above the pelvis
# origin. (Behind the torso, at x = -0.15 m, the bottle's weight moves the robot's resting COP to
# x = -0.035 m, outside the firm-contact region (x- = -0.03 m): the estimator then stays gated and
# the robot falls after 7 s of Experiment III; see the README.)
X_PELVIS_TRAY = RigidTransform([0.14, 0.0, 0.11])

EVALUATION_FIELDS = (
    "pelvis_roll", "pelvis_pitch", "pelvis_yaw", "pelvis_height",
    "foot_tilt_left", "foot_tilt_right", "bottle_tilt", "bottle_offset",
)


@functools.lru_cache(maxsize=4)
def balanced_posture() -> tuple[float, ...]:
    """Standing posture with the whole-body COM straight above B's origin (the ankles).

    The admittance's equilibrium on flat ground is ``q0 = 0``, the COM above B's origin; the
    robot starts there so that the first COM reference is where the COM already is.  Solved
    once with :func:`~slopebal_drake.systems.com_inverse_kinematics.solve_com_posture` at the
    nominal posture's COM height, pelvis upright, upper body nominal (cached).

    Returns:
        the 23 link-side joint angles [rad], ``JOINT_NAMES`` order.

    Raises:
        RuntimeError: the IK finds no solution (from ``solve_com_posture``).
    """
    program = ComIkProgram()
    z = float(program.p_BCom_nominal[2])
    return tuple(float(v) for v in solve_com_posture([0.0, 0.0, z]))


def board_profile_from_scenario(s: Scenario) -> BoardProfile:
    """The board's commanded motion from the scenario's (degree-valued) board section.

    Args:
        s: the scenario; its ``board`` angles in [deg], rates in [deg/s], periods and times in [s].

    Returns:
        the :class:`~slopebal_drake.robot.board.BoardProfile` (roll, pitch), angles in [rad],
        rates in [rad/s], times in [s].
    """

    def axis(a) -> AxisProfile:
        return AxisProfile(
            offset=math.radians(a.offset_deg),
            sinusoids=tuple(
                Sinusoid(math.radians(x.amplitude_deg), x.period_s, math.radians(x.phase_deg))
                for x in a.sinusoids
            ),
            ramp_to=0.0 if a.ramp_to_deg is None else math.radians(a.ramp_to_deg),
            ramp_rate=math.radians(a.ramp_rate_deg_s),
        )

    b = s.board
    return BoardProfile(axis(b.roll), axis(b.pitch), start=b.start_s, ramp_in=b.ramp_in_s)


def sensor_config_from_scenario(s: Scenario) -> SensorConfig:
    """Seeded sensor noise and biases from the scenario (ideal sensors when all are zero).

    Args:
        s: the scenario; ``sensors`` holds F/T force [N] and torque [N m] standard deviations,
            F/T force biases [N], IMU angle noise and bias [rad], encoder noise [rad], spring
            deflection noise [rad].

    Returns:
        a :class:`~slopebal_drake.sensors.SensorConfig` (None entries: ideal), seeds
        ``s.seed`` (F/T), ``s.seed + 1`` (IMU), ``s.seed + 2`` (encoders: the angles, and the
        deflections on a stream of their own).
    """
    n = s.sensors
    ft = None
    if n.ft_force_std_n or n.ft_torque_std_nm or any(n.ft_force_bias_n):
        ft = SensorNoise(std=(n.ft_torque_std_nm,) * 3 + (n.ft_force_std_n,) * 3,
                         bias=(0.0, 0.0, 0.0, *n.ft_force_bias_n), seed=s.seed)
    imu = None
    if n.imu_angle_std_rad or any(n.imu_bias_rad):
        imu = SensorNoise(std=n.imu_angle_std_rad, bias=tuple(n.imu_bias_rad), seed=s.seed + 1)
    enc = None
    if n.encoder_std_rad:
        enc = SensorNoise(std=n.encoder_std_rad, seed=s.seed + 2)
    deflection = None
    if n.deflection_std_rad:  # its own stream of the encoders' seed
        deflection = SensorNoise(std=n.deflection_std_rad, seed=s.seed + 2)
    return SensorConfig(ft=ft, imu_orientation=imu, encoder_position=enc, deflection=deflection)


class AdmittanceStabilityWarning(UserWarning):
    """The scenario's admittance is eq. (12) at gains its discrete law cannot hold stable."""


def _warn_if_eq12_unstable(admittance: AdmittanceParams) -> None:
    """Warn when eq. (12)'s fast mode grows, per axis, in the reduced model of Fig. 3.

    The reduced model's pendulum has the controller's ``m``, ``l``, ``K_s``, gains and period,
    and ``I = m l^2 + 1 kg m^2``; its fast mode grows at ``(B_d^2 - K_d I) / (2 I B_d)`` to first
    order in ``T`` (:func:`~slopebal_drake.analysis.reduced_model.fast_mode_asymptote`), so it
    is unstable above a virtual damping ratio of 1/2.  Only a warning: the run goes on, as
    ``experiment_II_paper_gains.yaml`` needs (it shows the instability).
    """
    if not admittance.compliant:
        return
    from slopebal_drake.analysis.reduced_model import ReducedModelParams, fast_mode_asymptote

    for i, (axis, name) in enumerate((("x", "lateral"), ("y", "sagittal"))):
        p = ReducedModelParams(axis=axis, m=admittance.m, l=admittance.l, K_s=admittance.K_s[i],
                               K_d=admittance.K_d[i], B_d=admittance.B_d[i], T=admittance.T)
        growth = fast_mode_asymptote(p).growth_rate_per_s
        if growth > 0.0:
            warnings.warn(AdmittanceStabilityWarning(
                f"controller.compliant: true (eq. (12)) with {name} K_d {p.K_d:g}, B_d {p.B_d:g} "
                f"has virtual damping ratio {p.damping_ratio:.2f} > 0.5 (I = m l^2 + 1 = {p.I:.2f} "
                f"kg m^2 with this robot's m = {p.m:.2f} kg, l = {p.l:.3f} m): "
                f"its discrete law is unstable in the reduced model of Fig. 3, the fast mode "
                f"growing at {growth:.2f} 1/s (docs/stability.md; the experiments use eq. (13), "
                "compliant: false)"), stacklevel=3)


def controller_params_from_scenario(s: Scenario, nominal_com_B: np.ndarray,
                                    mass: float,
                                    estimator_mode: str | None = None) -> ControllerParams:
    """Controller parameters from the scenario and the robot's nominal COM.

    The admittance's pendulum length ``l`` is the distance from B's origin to the nominal COM,
    ``m`` the robot's whole mass times ``1 + controller.mass_error`` (the IK places the whole
    robot's COM); its initial state is the nominal COM's lean, ``theta_d_init`` from eq. (15)
    inverted and ``tau_init = -m g l sin(theta_d_init)`` (static balance, ``tau = -tau_g``), so
    that the first COM reference equals the nominal COM and the first IK solution is the
    nominal posture.  Every block's period ``T`` is ``controller.period_s``.

    Args:
        s: the scenario (its ``controller`` section).
        nominal_com_B: the COM in B of the posture the joints are commanded to at t = 0, in
            the controller's (rigid) kinematic model (3) [m]
            (:func:`slopebal_drake.robot.model.nominal_com_in_base`).
        mass: the simulated robot's total mass [kg].
        estimator_mode: overrides ``s.controller.estimator_mode`` (None: the scenario's).

    Returns:
        the :class:`~slopebal_drake.controller.ControllerParams` (fault monitors off; see
        :func:`slopebal_drake.faults.with_fault_monitoring`).
    """
    c = s.controller
    mass = mass * (1.0 + c.mass_error)  # the controller's model mass (a model error)
    l = float(np.linalg.norm(nominal_com_B))
    theta0 = (math.atan2(-nominal_com_B[1], nominal_com_B[2]),
              math.atan2(nominal_com_B[0], nominal_com_B[2]))
    g = 9.81
    tau0 = tuple(-mass * g * l * math.sin(th) for th in theta0)
    base = AdmittanceParams.for_variant(s.robot_variant)
    admittance = AdmittanceParams(
        K_d=tuple(c.K_d), B_d=tuple(c.B_d),
        K_s=base.K_s if c.K_s is None else tuple(c.K_s),
        m=mass, l=l, T=c.period_s, compliant=c.compliant,
        theta_d_init=theta0, tau_init=tau0,
    )
    _warn_if_eq12_unstable(admittance)
    xm, xp, ym, yp = c.cop_region
    mode = estimator_mode or c.estimator_mode
    baseline = BASELINE_MODES[mode](T=c.period_s) if mode in BASELINE_MODES else None
    estimator = EstimatorParams(
        mode="none" if baseline is not None else mode, x_cop_minus=xm, x_cop_plus=xp,
        y_cop_minus=ym, y_cop_plus=yp, T=c.period_s,
    )
    lowpass = FilterParams(cutoff_hz=c.filter_cutoff_hz, T=c.period_s)
    sc = c.sag_compensation
    sag = (SagCompensatorParams(time_constant_s=sc.time_constant_s, gain=sc.gain, T=c.period_s)
           if sc.enabled else None)
    return ControllerParams(resultant=FootForceTorqueParams(T=c.period_s), estimator=estimator,
                            filter=lowpass, compensator=CompensatorParams(T=c.period_s),
                            admittance=admittance,
                            ik=ComIkParams(T=c.period_s, newton_tol=c.ik_newton_tol,
                                           velocity=c.ik_velocity,
                                           velocity_cutoff_hz=c.ik_velocity_cutoff_hz),
                            baseline=baseline, sag=sag)


class EvaluationMonitor(LeafSystem):
    """Evaluation-only quantities the paper's figures show, from the plant's true state.

    .. pydrake_system::

        name: EvaluationMonitor
        input_ports:
        - plant_state
        output_ports:
        - evaluation

    Output ``evaluation`` (8), see :data:`EVALUATION_FIELDS`: waist (pelvis) roll, pitch, yaw in
    W [rad]; pelvis height [m]; tilt of each sole relative to the board (angle between their
    normals) [rad]; the bottle's tilt from the vertical [rad] and the horizontal distance of its
    centre from the tray centre [m] (zeros without a bottle).  The controller never reads it.

    Input ``plant_state``: the plant's full state port ``[q; v]``.

    Args:
        plant: the finalized MultibodyPlant.
        robot: the robot model instance.
        bottle: the Experiment III bottle and tray (None: no bottle).
    """

    def __init__(self, plant, robot, bottle: props.BottleGeometry | None):
        super().__init__()
        self._plant = plant
        self._ctx = plant.CreateDefaultContext()
        self._pelvis = plant.GetBodyByName(m.PELVIS_BODY, robot)
        self._feet = [plant.GetBodyByName(n, robot) for n in m.FOOT_BODIES]
        self._board = plant.GetBodyByName(BOARD_BODY)
        self._bottle = bottle
        if bottle is not None:
            self._bottle_body = plant.GetBodyByName(bottle.bottle_body)
            self._tray_body = plant.GetBodyByName(bottle.tray_body)
        self._x = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self.DeclareVectorOutputPort("evaluation", BasicVector(len(EVALUATION_FIELDS)),
                                     self._calc)

    def _calc(self, context, output):
        plant, ctx = self._plant, self._ctx
        plant.SetPositionsAndVelocities(ctx, self._x.Eval(context))
        X_WP = plant.EvalBodyPoseInWorld(ctx, self._pelvis)
        rpy = RollPitchYaw(X_WP.rotation()).vector()
        z_board = plant.EvalBodyPoseInWorld(ctx, self._board).rotation().matrix()[:, 2]
        tilts = []
        for foot in self._feet:
            z = plant.EvalBodyPoseInWorld(ctx, foot).rotation().matrix()[:, 2]
            tilts.append(math.acos(float(np.clip(z @ z_board, -1.0, 1.0))))
        bottle_tilt = bottle_offset = 0.0
        if self._bottle is not None:
            X_WBottle = plant.EvalBodyPoseInWorld(ctx, self._bottle_body)
            X_WTray = plant.EvalBodyPoseInWorld(ctx, self._tray_body)
            bottle_tilt = math.radians(props.bottle_tilt_deg(X_WBottle.rotation()))
            p = X_WTray.inverse().multiply(X_WBottle.translation())
            bottle_offset = float(np.hypot(p[0], p[1]))
        output.SetFromVector([*rpy, X_WP.translation()[2], *tilts, bottle_tilt, bottle_offset])


@dataclass
class ClosedLoop:
    """The built diagram and named handles into it (returned by :func:`build_diagram`).

    Attributes:
        diagram: the whole diagram, named ``slopebal_<scenario>_<mode>``.
        scenario: the scenario it was built from.
        robot_on_board: plant, scene graph and model-instance handles.
        sensors: the sensor systems (``ft``, ``imu``, ``encoders``, ``ground_truth``).
        controller: the controller sub-diagram and its blocks.
        evaluation: the :class:`EvaluationMonitor`.
        loggers: channel name -> ``VectorLogSink`` (:data:`CONTROLLER_CHANNELS`,
            ``ground_truth``, ``evaluation``, and ``bob_push`` with an impact).
        pendulum: the impact pendulum (Experiment I), else None.
        bottle: the bottle and tray (Experiment III), else None.
        estimator_mode: the estimator mode the controller was built with.
        replay: the Meshcat recorder when ``replay=True``, else None.
    """

    diagram: Diagram
    scenario: Scenario
    robot_on_board: RobotOnBoard
    sensors: Sensors
    controller: Controller
    evaluation: EvaluationMonitor
    loggers: dict = field(default_factory=dict)
    pendulum: props.PendulumGeometry | None = None
    bottle: props.BottleGeometry | None = None
    estimator_mode: str = "logic"
    replay: ReplayRecorder | None = None

    @property
    def plant(self):
        """The MultibodyPlant."""
        return self.robot_on_board.plant


# Logged channels: name -> the controller sub-diagram's exported output port "<block>.<port>".
CONTROLLER_CHANNELS = {
    "tau": "resultant.tau",
    "f_z": "resultant.f_z",
    "p_cop": "resultant.p_cop",
    "alpha_est": "estimator.alpha_est",
    "alpha_foot": "estimator.alpha_foot",
    "gate": "estimator.gate",
    "alpha_filter": "filter.alpha_filter",
    "alpha_filter_dot": "filter.alpha_filter_dot",
    "q0": "compensator.q0",
    "R_body": "compensator.R_body",
    "theta_d": "admittance.theta_d",
    "p_BCom_d": "admittance.p_BCom_d",
    "ik_failures": "ik.ik_failures",
    **faults.FAULT_CHANNELS,  # issue 8: per-block fault counts (slopebal_drake.faults)
}


def _add_torso_collision(plant, robot) -> None:
    """The torso shell (the box the model draws) as collision geometry, for the impact."""
    torso = plant.GetBodyByName(TORSO_BODY, robot)
    proximity = ProximityProperties()
    proximity.AddProperty("material", "coulomb_friction", CoulombFriction(0.3, 0.3))
    proximity.AddProperty("material", "hunt_crossley_dissipation", 5.0)
    proximity.AddProperty("material", "relaxation_time", 0.01)
    plant.RegisterCollisionGeometry(torso, RigidTransform(TORSO_SHELL_CENTER),
                                    Box(*TORSO_SHELL_SIZE), "torso_shell", proximity)


def torso_strike_point(plant, robot, context, height: float, direction: str) -> np.ndarray:
    """Point of the torso shell's front (or back) face at ``height`` above W's origin [m].

    Args:
        plant: the MultibodyPlant (with the torso body).
        robot: the robot model instance.
        context: the plant's context (the posture to measure).
        height: strike height above W's origin (the board's top surface) [m].
        direction: ``"front"`` (the shell's face on the torso frame's +x side) or ``"back"``.

    Returns:
        ``[x, y, height]`` in W [m]: the face centre's ``x``, ``y`` at the given height.

    Raises:
        ScenarioError: ``height`` is not on the shell's face in this posture (the bob would
            strike an edge, or nothing).
    """
    X_WT = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(TORSO_BODY, robot))
    sign = 1.0 if direction == "front" else -1.0
    centre = np.array(TORSO_SHELL_CENTER) + [sign * TORSO_SHELL_SIZE[0] / 2, 0, 0]
    face = X_WT.multiply(centre)
    half = TORSO_SHELL_SIZE[2] / 2
    low, high = (X_WT.multiply(centre + [0, 0, dz])[2] for dz in (-half, half))
    if not low <= height <= high:
        raise ScenarioError(
            f"impact.target_height_m = {height:g} m is off the torso shell's {direction} face, "
            f"which spans {low:.3f} to {high:.3f} m above the soles in the standing posture")
    return np.array([face[0], face[1], height])


def _catch_time(im) -> float:
    """When the bob is taken back [s]: ``catch_delay_s`` after the computed impact, or never."""
    return props.strike_time(im) + im.catch_delay_s if im.catch else math.inf


def plant_config_from_scenario(scenario: Scenario) -> PlantConfig:
    """The plant's configuration for a scenario: robot variant and springs, contact model,
    time step, the board's profile and surface (``board.friction``), the balanced posture."""
    board = BoardParams(friction=board_friction_for_contact(scenario.board.friction, m.FRICTION))
    return PlantConfig(
        variant=scenario.robot_variant, contact=scenario.contact,
        time_step=scenario.time_step_s, board_profile=board_profile_from_scenario(scenario),
        board=board,
        posture=balanced_posture(),
        spring_scale=m.SpringScale(**dataclasses.asdict(scenario.spring_scale)),
    )


def impact_target_point(scenario: Scenario) -> np.ndarray:
    """Where the impact's bob strikes the torso, in W [m]: the shell's face at the scenario's
    target height, the robot in its standing posture.  The pendulum's pivot depends on it, so
    the plant is built twice for an impact: once here to measure the torso, once with the
    pendulum in place.  Also a check before a run (the CLI calls it).

    Raises:
        ScenarioError: the target height is off the shell's face.
    """
    im = scenario.impact
    probe = build_robot_on_board(DiagramBuilder(), plant_config_from_scenario(scenario))
    ctx = probe.plant.CreateDefaultContext()
    return torso_strike_point(probe.plant, probe.robot, ctx, im.target_height_m, im.direction)


def build_diagram(scenario: Scenario, *, estimator_mode: str | None = None,
                  log_period: float = 5e-3, replay: bool = False,
                  break_admittance_tau: bool = False,
                  admittance_tau_delay: Mapping[str, int] | None = None,
                  replace: Mapping[str, Callable[[], System]] | None = None) -> ClosedLoop:
    """Build the experiment's diagram.

    Args:
        scenario: a validated :class:`~slopebal_drake.scenario.Scenario`.
        estimator_mode: overrides ``scenario.controller.estimator_mode`` (Experiment I runs
            the same scenario once per mode).
        log_period: period of the vector loggers [s].
        replay: add a Meshcat recorder (:mod:`slopebal_drake.replay`); off by default so that
            runs without ``--html`` carry no visualiser.
        break_admittance_tau: analysis only (:mod:`slopebal_drake.analysis.full_robot`): the
            F/T feedback is opened at the admittance's torque input, which becomes the
            diagram's input port ``admittance.tau`` (see
            :func:`~slopebal_drake.controller.build_controller`); default False.
        admittance_tau_delay: analysis only: ``{axis: periods}`` (axes ``lateral``: about
            ``B_x``, ``sagittal``: about ``B_y``; periods >= 1) of delay added between the F/T
            resultant's torque and the admittance's ``tau``, on those axes only.  It is the
            delay a loop's delay margin is about (the loop broken at the same input), which a
            sensor latency (``sensors.latency_s``) is not: that delays both axes and every
            other signal the F/T feeds.  Each delayed axis goes through a
            :class:`~slopebal_drake.systems.sensor_delay.SensorDelay` named
            ``admittance_tau_delay_<axis>`` (:data:`TAU_DELAY`).  None or empty: none.
        replace: controller blocks swapped for your own systems, ``{block name: factory}``
            (a zero-argument callable returning a new Drake System each time, so the same
            mapping serves every run); see
            :func:`~slopebal_drake.controller.build_controller` for the port contract.  The
            closed loop logs the ports it reads from each block; a replacement's ``fault_count``
            is logged if it has one.

    Returns:
        :class:`ClosedLoop` handles; ``loggers`` maps channel names (see
        :mod:`slopebal_drake.metrics`) to ``VectorLogSink`` systems.
    """
    mode = estimator_mode or scenario.controller.estimator_mode
    tau_delay = _check_tau_delay(admittance_tau_delay, break_admittance_tau)
    builder = DiagramBuilder()
    extras: dict = {}

    def prefinalize(plant, robot):
        if scenario.impact.enabled:
            _add_torso_collision(plant, robot)
            extras["impact_pending"] = True
        if scenario.bottle.enabled:
            b = scenario.bottle
            extras["bottle"] = props.add_bottle(
                plant, m.PELVIS_BODY, mass=b.mass_kg, height=b.height_m, radius=b.radius_m,
                X_PelvisTray=X_PELVIS_TRAY,
            )

    config = plant_config_from_scenario(scenario)
    pendulum = None
    if scenario.impact.enabled:
        im = scenario.impact
        target = impact_target_point(scenario)

        def prefinalize_with_pendulum(plant, robot):
            prefinalize(plant, robot)
            extras["pendulum"] = props.add_impact_pendulum(
                plant, mass=im.mass_kg, length=im.length_m, impact_angle_deg=im.impact_angle_deg,
                target_point_W=target, direction=im.direction,
            )

        handles = build_robot_on_board(builder, config,
                                       prefinalize_callback=prefinalize_with_pendulum)
        pendulum = extras["pendulum"]
    else:
        handles = build_robot_on_board(builder, config, prefinalize_callback=prefinalize)
    plant, robot = handles.plant, handles.robot
    bottle = extras.get("bottle")
    if bottle is not None:
        # Stand the bottle upright on the tray's centre, 1 mm above it, in the default pose.
        ctx = plant.CreateDefaultContext()
        X_WTray = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName(bottle.tray_body))
        p_W = X_WTray.translation() + [0.0, 0.0, 0.5 * bottle.height + 1e-3]
        plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName(bottle.bottle_body),
                                             RigidTransform(p_W))

    if pendulum is not None:
        im = scenario.impact
        joint = plant.GetJointByName("impact_pendulum_joint")
        joint.set_default_angle(math.radians(im.release_angle_deg))
        hold = builder.AddNamedSystem(
            "pendulum_hold",
            props.PendulumHold(im.mass_kg, im.length_m, im.release_angle_deg, im.release_time_s,
                               catch_time=_catch_time(im)),
        )
        instance = plant.GetModelInstanceByName("impact_pendulum")
        builder.Connect(plant.get_state_output_port(instance), hold.get_input_port())
        builder.Connect(hold.get_output_port(), plant.get_actuation_input_port(instance))

    sensors = add_sensors(builder, handles, sensor_config_from_scenario(scenario))

    # The controller's initial COM reference: the COM of the posture its joints are commanded
    # to at t = 0, in its own (rigid) kinematic model, so that the first IK solution is that
    # posture and the first command continues the posture hold the robot stands in.  Not the
    # simulated robot's COM at its rest pose: the series-elastic joints sag under gravity
    # (about 0.8 cm back), and a reference taken from there stepped the hip, knee and ankle
    # commands by up to 0.034 rad at the first tick (a 34 rad/s v_d spike) and jolted the robot.
    com_B = m.nominal_com_in_base(handles.posture)
    mass_total = plant.CalcTotalMass(plant.CreateDefaultContext(), [robot])
    params = controller_params_from_scenario(scenario, com_B, mass_total, mode)
    params = faults.with_fault_monitoring(params)  # issue 8: every block reports held inputs
    controller = build_controller(params, m.actuated_joint_names(plant, robot),
                                  posture=handles.posture,
                                  break_admittance_tau=break_admittance_tau or bool(tau_delay),
                                  replace=replace)
    builder.AddNamedSystem("controller", controller.diagram)
    if break_admittance_tau:
        builder.ExportInput(controller.diagram.GetInputPort("admittance.tau"), "admittance.tau")
    ctrl = controller.diagram
    if tau_delay:
        _close_through_tau_delay(builder, ctrl, tau_delay, scenario.controller.period_s)
    # Sensors -> controller, through a fault injector if the scenario has faults (issue 8),
    # delayed by the scenario's sensing latency if it has one.
    sensed = _with_latency(builder, sensors, scenario)
    faults.connect_sensors(builder, sensed, ctrl, faults.injections_from_scenario(scenario))
    builder.Connect(ctrl.GetOutputPort("desired_state"), plant.get_desired_state_input_port(robot))

    evaluation = builder.AddNamedSystem("evaluation", EvaluationMonitor(plant, robot, bottle))
    builder.Connect(plant.get_state_output_port(), evaluation.get_input_port())

    loggers = {}
    for channel, port_name in CONTROLLER_CHANNELS.items():
        if channel in faults.FAULT_CHANNELS and not ctrl.HasOutputPort(port_name):
            continue  # a replaced block without a fault monitor, or an option left off
        loggers[channel] = LogVectorOutput(ctrl.GetOutputPort(port_name), builder, log_period)
    loggers["ground_truth"] = LogVectorOutput(
        sensors.ground_truth.GetOutputPort("summary"), builder, log_period)
    loggers["evaluation"] = LogVectorOutput(evaluation.get_output_port(), builder, log_period)
    if pendulum is not None:  # how hard the bob pushes (evaluation only)
        push = builder.AddNamedSystem("bob_push", props.BobPushMonitor(
            plant, "impact_pendulum_bob", scenario.time_step_s))
        builder.Connect(plant.get_contact_results_output_port(),
                        push.GetInputPort("contact_results"))
        builder.Connect(plant.get_state_output_port(plant.GetModelInstanceByName("impact_pendulum")),
                        push.GetInputPort("pendulum_state"))
        loggers["bob_push"] = LogVectorOutput(push.get_output_port(), builder, log_period)
    for name, logger in loggers.items():
        logger.set_name(f"log_{name}")

    recorder = add_replay_recorder(builder, handles.scene_graph) if replay else None
    diagram = builder.Build()
    diagram.set_name(f"slopebal_{scenario.name}_{mode}")
    return ClosedLoop(diagram=diagram, scenario=scenario, robot_on_board=handles,
                      sensors=sensors, controller=controller, evaluation=evaluation,
                      loggers=loggers, pendulum=pendulum, bottle=bottle, estimator_mode=mode,
                      replay=recorder)


class _DelayedPorts:
    """Stands in for a sensor system: ``GetOutputPort(name)`` of a :class:`SensorDelay`."""

    def __init__(self, delay, names: dict[str, str]):
        self._delay, self._names = delay, names

    def GetOutputPort(self, name):
        return self._delay.GetOutputPort(self._names[name])


#: Prefix of the names of the :class:`~slopebal_drake.systems.sensor_delay.SensorDelay` systems
#: that ``build_diagram(admittance_tau_delay=...)`` puts in the F/T feedback, one per delayed
#: axis: ``admittance_tau_delay_<axis>``, with one port ``tau`` (size 1, N m).
TAU_DELAY = "admittance_tau_delay"
#: The F/T torque's axes, in its order: tau[0] about B_x (lateral), tau[1] about B_y (sagittal);
#: also the analysis's axes (`analysis.full_robot.AXES`).
TAU_AXES = ("lateral", "sagittal")


def _check_tau_delay(delays: Mapping[str, int] | None, break_admittance_tau: bool
                     ) -> dict[str, int]:
    """``{axis: periods}`` in :data:`TAU_AXES` order, validated (ValueError naming the field)."""
    delays = dict(delays or {})
    for axis, periods in delays.items():
        if axis not in TAU_AXES:
            raise ValueError(f"admittance_tau_delay: axis {axis!r} must be one of "
                             f"{', '.join(TAU_AXES)}")
        if isinstance(periods, bool) or not isinstance(periods, int | np.integer) or periods < 1:
            raise ValueError(f"admittance_tau_delay[{axis!r}] must be a whole number of "
                             f"periods >= 1 (got {periods!r})")
    if delays and break_admittance_tau:
        raise ValueError("admittance_tau_delay closes the loop at the admittance's tau, "
                         "break_admittance_tau opens it there: choose one")
    return {axis: int(delays[axis]) for axis in TAU_AXES if axis in delays}


def _close_through_tau_delay(builder, ctrl, delays: dict[str, int], period: float) -> None:
    """Connect the controller's ``resultant.tau`` to its (opened) ``admittance.tau``, each axis
    in ``delays`` through a :class:`SensorDelay` of that many periods, the others directly
    (Drake's Demultiplexer and Multiplexer split and join the axes)."""
    from pydrake.systems.primitives import Demultiplexer, Multiplexer

    from slopebal_drake.systems.sensor_delay import SensorDelay

    split = builder.AddNamedSystem("admittance_tau_split", Demultiplexer(2, 1))
    join = builder.AddNamedSystem("admittance_tau_join", Multiplexer(2))
    builder.Connect(ctrl.GetOutputPort("resultant.tau"), split.get_input_port())
    builder.Connect(join.get_output_port(), ctrl.GetInputPort("admittance.tau"))
    for k, axis in enumerate(TAU_AXES):
        if axis not in delays:
            builder.Connect(split.get_output_port(k), join.get_input_port(k))
            continue
        delay = builder.AddNamedSystem(f"{TAU_DELAY}_{axis}",
                                       SensorDelay({"tau": 1}, delays[axis], period))
        builder.Connect(split.get_output_port(k), delay.get_input_port())
        builder.Connect(delay.get_output_port(), join.get_input_port(k))


def _with_latency(builder, sensors: Sensors, scenario: Scenario):
    """``sensors``, or (with ``sensors.latency_s``) a stand-in whose controller-facing output
    ports of the sensors in ``sensors.latency_signals`` come out of a
    :class:`~slopebal_drake.systems.sensor_delay.SensorDelay`."""
    steps = round(scenario.sensors.latency_s / scenario.controller.period_s)
    if steps < 1:
        return sensors
    from types import SimpleNamespace

    from slopebal_drake.scenario import latency_signals
    from slopebal_drake.systems.sensor_delay import SensorDelay

    late = latency_signals(scenario.sensors)
    # per sensor: the system and {SensorDelay port: that system's port}
    groups = {"ft": (sensors.ft, {"wrench_left": "wrench_left", "wrench_right": "wrench_right"}),
              "imu": (sensors.imu, {"imu_orientation": "orientation"}),
              "encoders": (sensors.encoders, {"q": "q"})}
    if scenario.controller.sag_compensation.enabled:  # the springs' deflection is late too
        groups["encoders"][1]["deflection"] = "deflection"
    sources = {}  # the SensorDelay's ports, in the order sensors.latency_signals lists them
    for group in late:
        system, ports = groups[group]
        sources.update({name: (system, port) for name, port in ports.items()})
    sizes = {name: system.GetOutputPort(port).size()
             for name, (system, port) in sources.items()}
    delay = builder.AddNamedSystem(
        "sensor_latency", SensorDelay(sizes, steps, scenario.controller.period_s))
    for name, (system, port) in sources.items():
        builder.Connect(system.GetOutputPort(port), delay.GetInputPort(name))
    delayed = {group: (_DelayedPorts(delay, {port: name for name, port in ports.items()})
                       if group in late else system)
               for group, (system, ports) in groups.items()}
    return SimpleNamespace(
        ft=delayed["ft"], imu=delayed["imu"], encoders=delayed["encoders"],
        ground_truth=sensors.ground_truth,
    )


def collect_logs(loop: ClosedLoop, root_context) -> dict:
    """The run's logs as the channel mapping of :mod:`slopebal_drake.metrics`.

    Args:
        loop: the built :class:`ClosedLoop`.
        root_context: the simulator's root context after the run.

    Returns:
        ``{channel: array (size, n_samples)}``: the :data:`CONTROLLER_CHANNELS` (units of the
        controller ports), ``t`` (n_samples,) [s], ``board_angles`` (2) [rad],
        ``alpha_true`` (2) [rad], ``p_cop_true`` (2, in B) [m], ``com_B`` (3) [m],
        ``pelvis_rpy`` (3) [rad],
        ``pelvis_height`` (1) [m], ``foot_tilt`` (2) [rad], ``bottle_tilt`` (1) [rad],
        ``bottle_offset`` (1) [m], ``feet_board`` (6: the left and right sole points under the
        foot frames' origins, in the board's frame) [m], and ``bob_push`` with an impact.
    """
    logs = {}
    t = None
    for channel in CONTROLLER_CHANNELS:
        if channel not in loop.loggers:  # a replaced block's fault count, if it has none
            continue
        log = loop.loggers[channel].FindLog(root_context)
        t = log.sample_times()
        logs[channel] = log.data()
    gt = loop.loggers["ground_truth"].FindLog(root_context).data()
    ev = loop.loggers["evaluation"].FindLog(root_context).data()
    idx = {n: i for i, n in enumerate(SUMMARY_FIELDS)}
    logs["t"] = t
    logs["board_angles"] = gt[[idx["board_roll"], idx["board_pitch"]]]
    logs["alpha_true"] = gt[[idx["alpha_x"], idx["alpha_y"]]]
    logs["p_cop_true"] = gt[[idx["cop_B_x"], idx["cop_B_y"]]]
    logs["com_B"] = gt[[idx["com_B_x"], idx["com_B_y"], idx["com_B_z"]]]
    logs["feet_board"] = gt[idx["l_foot_board_x"]:idx["r_foot_board_z"] + 1]
    e = {n: i for i, n in enumerate(EVALUATION_FIELDS)}
    logs["pelvis_rpy"] = ev[[e["pelvis_roll"], e["pelvis_pitch"], e["pelvis_yaw"]]]
    logs["pelvis_height"] = ev[[e["pelvis_height"]]]
    logs["foot_tilt"] = ev[[e["foot_tilt_left"], e["foot_tilt_right"]]]
    logs["bottle_tilt"] = ev[[e["bottle_tilt"]]]
    logs["bottle_offset"] = ev[[e["bottle_offset"]]]
    if "bob_push" in loop.loggers:
        logs["bob_push"] = loop.loggers["bob_push"].FindLog(root_context).data()
    return logs

"""The paper's controller (Fig. 2) as one Drake sub-diagram of its blocks.

.. pydrake_system::

    name: BalanceController
    input_ports:
    - wrench_left
    - wrench_right
    - imu_orientation
    - q
    - deflection (with params.sag)
    output_ports:
    - desired_state
    - <block>.<port> (monitoring)

The controller reads sensors only: the two foot F/T wrenches (6 each, sensor frame), the IMU's
orientation (4, quaternion wxyz, pelvis in W) and the encoders' link-side joint angles (23,
``JOINT_NAMES`` order).  Its output is the desired state ``[q_d; v_d]`` of the plant's
position-controlled motor sides, in the plant's actuator order.

Signal flow (each arrow is one connection in the sub-diagram)::

    wrench_l, wrench_r -> FootForceTorqueResultant -> tau ----------------> DiscreteAdmittance
                                                   \\-> p_cop -> LogicTerrainEstimator
    imu_orientation, q ------------------------------------------/      |
      alpha_est -> InclinationFilter -> alpha_filter(_dot) -> AttitudeCompensator -> q0, q0_dot
                                     \\-> alpha (gravity torque, eq. 14) -> DiscreteAdmittance
    DiscreteAdmittance -> p_BCom_d -> ComInverseKinematics <- R_body <- AttitudeCompensator
    ComInverseKinematics -> desired_state
    (with params.sag: ComInverseKinematics -> SpringSagCompensator <- deflection; its output is
    desired_state, the IK's motor targets less the springs' low-passed deflection)

Estimator modes (``params.estimator.mode``): ``"logic"`` (the paper), ``"always_update"`` (the
paper's "without logic" comparison: the gate always open) and ``"none"`` (flat-ground
assumption: the estimate never leaves its initial value 0, so ``q0 = 0`` and ``R_body = I``;
``alpha_foot`` is still computed, for monitoring).  Baselines (``params.baseline`` set, modes
``imu_pi`` and ``cop_integral``): the block named ``estimator`` is then
:class:`~slopebal_drake.systems.imu_pi_estimator.ImuPiEstimator` or
:class:`~slopebal_drake.systems.cop_integral_estimator.CopIntegralEstimator`, whose
``alpha_est`` feeds the filter; the logic estimator runs beside it as ``foot_estimator`` (with
``params.estimator``, which :func:`slopebal_drake.diagram.controller_params_from_scenario` sets
to mode ``none``; :func:`build_controller` does not force it) for its ``alpha_foot``, which the
baseline copies to its own ``alpha_foot`` port.  The exported ``estimator.*`` ports are then the
same in every mode provided ``params.estimator.fault_monitor`` is on (as
:func:`slopebal_drake.faults.with_fault_monitoring` sets it in the closed loop); without it the
logic estimator has no ``fault`` / ``fault_count`` ports while the baselines always do.

Any block can be swapped for a user's own Drake system (``build_controller(replace=...)``): the
replacement must have the output ports :data:`REPLACEABLE` names for that block, and every block
input is connected by its port name from :data:`SIGNALS`; the default blocks are wired through
the same table.

Every block's outputs are exported as ``<block>.<port>`` (e.g. ``estimator.alpha_est``) for
logging; callers connect only to exported ports.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from pydrake.systems.framework import Diagram, DiagramBuilder, System

from slopebal_drake.systems.attitude_compensator import AttitudeCompensator, CompensatorParams
from slopebal_drake.systems.com_inverse_kinematics import ComIkParams, ComInverseKinematics
from slopebal_drake.systems.cop_integral_estimator import CopIntegralEstimator, CopIntegralParams
from slopebal_drake.systems.discrete_admittance import AdmittanceParams, DiscreteAdmittance
from slopebal_drake.systems.foot_force_torque_resultant import (
    FootForceTorqueParams,
    FootForceTorqueResultant,
)
from slopebal_drake.systems.imu_pi_estimator import ImuPiEstimator, ImuPiParams
from slopebal_drake.systems.inclination_filter import FilterParams, InclinationFilter
from slopebal_drake.systems.logic_terrain_estimator import EstimatorParams, LogicTerrainEstimator
from slopebal_drake.systems.spring_sag_compensator import (
    SagCompensatorParams,
    SpringSagCompensator,
)


@dataclass(frozen=True)
class ControllerParams:
    """All the controller's parameters (each block's dataclass, defaults = the paper's).

    Attributes:
        resultant: :class:`FootForceTorqueParams` of block ``resultant`` (eq. 16).
        estimator: :class:`EstimatorParams` of the logic estimator (eqs. 17-21): block
            ``estimator``, or ``foot_estimator`` when ``baseline`` is set.
        filter: :class:`FilterParams` of block ``filter`` (8 Hz low-pass).
        compensator: :class:`CompensatorParams` of block ``compensator`` (eqs. 22-25).
        admittance: :class:`AdmittanceParams` of block ``admittance`` (eqs. 11-15).
        ik: :class:`ComIkParams` of block ``ik``.
        baseline: :class:`ImuPiParams` or :class:`CopIntegralParams` to replace the logic
            estimator's ``alpha_est`` by a baseline (None: the paper's logic estimator).
        sag: :class:`SagCompensatorParams` to add block ``sag`` (not the paper's: the springs'
            low-passed deflection taken off the motor targets, reading the sensor input
            ``deflection``); None (default): no such block, the IK's output is the command.
    """

    resultant: FootForceTorqueParams = field(default_factory=FootForceTorqueParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    filter: FilterParams = field(default_factory=FilterParams)
    compensator: CompensatorParams = field(default_factory=CompensatorParams)
    admittance: AdmittanceParams = field(default_factory=AdmittanceParams)
    ik: ComIkParams = field(default_factory=ComIkParams)
    # A baseline estimator in place of the logic estimator's alpha_est (None: the logic one).
    baseline: ImuPiParams | CopIntegralParams | None = None
    # Spring-sag compensation after the IK (not in the paper; None: off, as the paper).
    sag: SagCompensatorParams | None = None


#: Estimator modes that are baselines (a block replacing the logic estimator's output), mapped
#: to their parameter dataclass.
BASELINE_MODES = {"imu_pi": ImuPiParams, "cop_integral": CopIntegralParams}


@dataclass
class Controller:
    """The built controller sub-diagram and handles to its blocks.

    Attributes:
        diagram: the sub-diagram (named ``controller``), ports as in the module docstring.
        resultant, estimator, filter, compensator, admittance, ik: the blocks, named the same
            in the sub-diagram (``estimator`` is a baseline's block when one is selected).
        params: the :class:`ControllerParams` it was built from.
        foot_estimator: the logic estimator that supplies ``alpha_foot`` beside a baseline or
            a replaced estimator; None otherwise.
    """

    diagram: Diagram
    resultant: FootForceTorqueResultant
    estimator: System  # LogicTerrainEstimator, a baseline, or a replacement
    filter: InclinationFilter
    compensator: AttitudeCompensator
    admittance: DiscreteAdmittance
    ik: ComInverseKinematics
    params: ControllerParams
    foot_estimator: LogicTerrainEstimator | None = None  # beside a baseline or a replacement
    sag: SpringSagCompensator | None = None  # with params.sag


#: The controller's exported sensor inputs, in port order: the F/T wrenches (6 each,
#: ``[torque [N m]; force [N]]`` in the sensor frames), the IMU quaternion wxyz (4, pelvis in W)
#: and the link-side joint angles (23, ``JOINT_NAMES`` order) [rad].
SENSOR_INPUTS = ("wrench_left", "wrench_right", "imu_orientation", "q")

#: The sensor input the controller exports only with ``params.sag`` (spring-sag compensation):
#: the springs' deflection ``q_link - q_motor`` (23, ``JOINT_NAMES`` order) [rad].
DEFLECTION_INPUT = "deflection"


class ReplacementError(ValueError):
    """A system given in ``build_controller(replace=...)`` breaks the controller's port
    contract (:data:`REPLACEABLE`, :data:`SIGNALS`); the message names the block and port."""


#: Blocks that ``build_controller(replace=...)`` can swap, with the output ports (name: size)
#: the other blocks and the closed loop's loggers read from each (None: ``2 n`` for n actuated
#: joints).  A replacement may have more ports; ``fault`` / ``fault_count`` are optional.
REPLACEABLE: dict[str, dict[str, int | None]] = {
    "resultant": {"tau": 2, "f_z": 1, "p_cop": 2},
    "estimator": {"alpha_est": 2, "alpha_foot": 2, "gate": 1},
    "filter": {"alpha_filter": 2, "alpha_filter_dot": 2},
    "compensator": {"q0": 2, "q0_dot": 2, "R_body": 4},
    "admittance": {"theta_d": 2, "p_BCom_d": 3},
    "ik": {"desired_state": None, "ik_failures": 1},
}

#: What feeds a block's input port, by the port's name: a sensor input of the sub-diagram
#: (None) or ``(block, output port)``.  ``alpha`` is the filtered estimate that eq. (14) reads;
#: ``alpha_foot_in`` is ``foot_estimator.alpha_foot`` (there only beside a baseline or a
#: replaced estimator).
SIGNALS: dict[str, tuple[str, str] | None] = {
    **{name: None for name in SENSOR_INPUTS},
    "tau": ("resultant", "tau"),
    "f_z": ("resultant", "f_z"),
    "p_cop": ("resultant", "p_cop"),
    "alpha_est": ("estimator", "alpha_est"),
    "alpha_foot": ("estimator", "alpha_foot"),
    "gate": ("estimator", "gate"),
    "alpha_foot_in": ("foot_estimator", "alpha_foot"),
    "alpha_filter": ("filter", "alpha_filter"),
    "alpha": ("filter", "alpha_filter"),
    "alpha_filter_dot": ("filter", "alpha_filter_dot"),
    "q0": ("compensator", "q0"),
    "q0_dot": ("compensator", "q0_dot"),
    "R_body": ("compensator", "R_body"),
    "theta_d": ("admittance", "theta_d"),
    "p_BCom_d": ("admittance", "p_BCom_d"),
}


def build_controller(params: ControllerParams, actuated_joint_names: list[str],
                     kinematic_plant=None, posture=None, *,
                     break_admittance_tau: bool = False,
                     replace: Mapping[str, System | Callable[[], System]] | None = None,
                     ) -> Controller:
    """Build the controller sub-diagram.

    Args:
        params: the blocks' parameters (the estimator mode is ``params.estimator.mode``).
        actuated_joint_names: link-side joint names in the simulation plant's actuator order
            (``slopebal_drake.robot.model.actuated_joint_names``); sets the layout of
            ``desired_state``.
        kinematic_plant: the controller's kinematic model (rigid URDF, ``MultibodyPlant(0.0)``)
            for the estimator's forward kinematics; built when None.
        posture: link-side posture (23) [rad] at which the IK locks the upper body and starts;
            the nominal posture when None.
        break_admittance_tau: analysis only (loop transfer at the F/T feedback): leave the
            admittance's ``tau`` input unconnected from the resultant and export it as the
            input ``admittance.tau``; default False (the loop closed).
        replace: blocks to swap for your own systems, ``{block name: system}`` (or a zero-argument
            callable returning one), names from :data:`REPLACEABLE`.  A replacement must have
            the output ports the rest of the loop reads from that block (``REPLACEABLE[name]``,
            same sizes); each of its input ports is connected by its name from
            :data:`SIGNALS` (a sensor input or another block's output).  Replacing
            ``estimator`` keeps the logic estimator as ``foot_estimator`` for
            ``alpha_foot_in``, as a baseline does.  A breach of this contract raises
            :class:`ReplacementError` naming the block and the port.

    Returns:
        A :class:`Controller` whose diagram exports the sensor inputs ``wrench_left``,
        ``wrench_right``, ``imu_orientation``, ``q`` (see :data:`SENSOR_INPUTS`), the output
        ``desired_state`` (``2 len(actuated_joint_names)``: ``[q_d [rad]; v_d [rad/s]]``) and
        every block output as ``<block>.<port>``.
    """
    builder = DiagramBuilder()
    chosen = _check_replacements(replace or {}, len(actuated_joint_names))
    if params.baseline is not None and "estimator" in chosen:
        raise ReplacementError("replace['estimator'] and a baseline estimator "
                               "(params.baseline) cannot both be given: choose one")

    def block(name, make):
        return builder.AddNamedSystem(name, chosen[name] if name in chosen else make())

    resultant = block("resultant", lambda: FootForceTorqueResultant(params.resultant))
    foot_estimator = None
    if params.baseline is not None or "estimator" in chosen:
        # The logic estimator only supplies alpha_foot (alpha_foot_in) beside the estimator.
        foot_estimator = builder.AddNamedSystem(
            "foot_estimator", LogicTerrainEstimator(kinematic_plant, params.estimator))
    if isinstance(params.baseline, ImuPiParams):
        estimator = builder.AddNamedSystem("estimator", ImuPiEstimator(params.baseline))
    elif params.baseline is not None:
        estimator = builder.AddNamedSystem("estimator", CopIntegralEstimator(params.baseline))
    else:
        estimator = block("estimator",
                          lambda: LogicTerrainEstimator(kinematic_plant, params.estimator))
    lowpass = block("filter", lambda: InclinationFilter(params.filter))
    compensator = block("compensator", lambda: AttitudeCompensator(params.compensator))
    admittance = block("admittance", lambda: DiscreteAdmittance(params.admittance))
    ik = block("ik", lambda: ComInverseKinematics(actuated_joint_names, params.ik, posture))
    systems = {"resultant": resultant, "estimator": estimator, "filter": lowpass,
               "compensator": compensator, "admittance": admittance, "ik": ik}
    if foot_estimator is not None:
        systems["foot_estimator"] = foot_estimator

    # Every block input is fed by its name (SIGNALS): from a sensor input of the sub-diagram,
    # exported once and shared, or from another block's output.
    sensor_ports: dict[str, list] = {name: [] for name in SENSOR_INPUTS}
    for name, system in systems.items():
        for k in range(system.num_input_ports()):
            port = system.get_input_port(k)
            signal = port.get_name()
            if name == "admittance" and signal == "tau" and break_admittance_tau:
                builder.ExportInput(port, "admittance.tau")
                continue
            if signal not in SIGNALS:
                raise ReplacementError(
                    f"controller block {name!r}: input port {signal!r} is not a controller "
                    f"signal (allowed: {', '.join(SIGNALS)})")
            if signal in sensor_ports:
                sensor_ports[signal].append(port)
                continue
            source_block, source_port = SIGNALS[signal]
            if source_block not in systems:
                raise ReplacementError(
                    f"controller block {name!r}: input port {signal!r} needs block "
                    f"{source_block!r}, which this controller does not have")
            source = systems[source_block].GetOutputPort(source_port)
            if source.size() != port.size():
                raise ReplacementError(
                    f"controller block {name!r}: input port {signal!r} has size {port.size()}, "
                    f"but {source_block}.{source_port} has size {source.size()}")
            builder.Connect(source, port)
    for signal, ports in sensor_ports.items():
        if not ports:
            raise ReplacementError(f"no controller block reads the sensor input {signal!r} "
                                   "(the controller exports every one of SENSOR_INPUTS)")
        index = builder.ExportInput(ports[0], signal)
        for port in ports[1:]:
            builder.ConnectInput(index, port)

    sag = None
    if params.sag is None:
        builder.ExportOutput(ik.GetOutputPort("desired_state"), "desired_state")
    else:
        sag = builder.AddNamedSystem("sag", SpringSagCompensator(actuated_joint_names,
                                                                 params.sag))
        builder.Connect(ik.GetOutputPort("desired_state"), sag.GetInputPort("desired_state_link"))
        builder.ExportInput(sag.GetInputPort("deflection"), DEFLECTION_INPUT)
        builder.ExportOutput(sag.GetOutputPort("desired_state"), "desired_state")
        systems["sag"] = sag
    for name in ("resultant", "estimator", "filter", "compensator", "admittance", "ik",
                 "foot_estimator", "sag"):
        system = systems.get(name)
        for k in range(system.num_output_ports() if system is not None else 0):
            port = system.get_output_port(k)
            builder.ExportOutput(port, f"{name}.{port.get_name()}")
    diagram = builder.Build()
    diagram.set_name("controller")
    return Controller(diagram, resultant, estimator, lowpass, compensator, admittance, ik, params,
                      foot_estimator, sag)


def _first_line(e: Exception) -> str:
    """The first non-empty line of an exception's message (pybind11's are several lines)."""
    lines = [line.strip() for line in str(e).splitlines() if line.strip()]
    return lines[0] if lines else ""


def _check_replacements(replace: Mapping, n_actuated: int) -> dict[str, System]:
    """The replacement systems by block name, checked against :data:`REPLACEABLE`."""
    out = {}
    for name, given in replace.items():
        if name not in REPLACEABLE:
            raise ReplacementError(f"replace: {name!r} is not a replaceable controller block "
                                   f"(allowed: {', '.join(REPLACEABLE)})")
        if isinstance(given, System):
            system = given
        else:
            try:
                system = given()
            except Exception as e:  # the user's factory: whatever it raises, named in one line
                raise ReplacementError(
                    f"replace[{name!r}]: calling {getattr(given, '__name__', given)!r} with no "
                    f"arguments failed ({type(e).__name__}: {_first_line(e)}); give a System "
                    "class or a callable that takes no arguments and returns a System"
                ) from None
        if not isinstance(system, System):
            raise ReplacementError(f"replace[{name!r}] must be a Drake System or a callable "
                                   f"returning one (got {type(system).__name__})")
        for port, size in REPLACEABLE[name].items():
            size = 2 * n_actuated if size is None else size
            if not system.HasOutputPort(port):
                raise ReplacementError(f"replace[{name!r}]: the system has no output port "
                                       f"{port!r} (required: {', '.join(REPLACEABLE[name])})")
            if system.GetOutputPort(port).size() != size:
                raise ReplacementError(f"replace[{name!r}]: output port {port!r} must have "
                                       f"size {size} (got {system.GetOutputPort(port).size()})")
        out[name] = system
    return out

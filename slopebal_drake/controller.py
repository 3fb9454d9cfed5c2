"""The paper's controller (Fig. 2) as one Drake sub-diagram of its blocks.

.. pydrake_system::

    name: BalanceController
    input_ports:
    - wrench_left
    - wrench_right
    - imu_orientation
    - q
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

The compensator is built with the default
:class:`~slopebal_drake.systems.attitude_compensator.CompensatorParams` (tilt model ``paper``,
fault-monitor period 1 ms): :class:`ControllerParams` has no field for it.

Every block's outputs are exported as ``<block>.<port>`` (e.g. ``estimator.alpha_est``) for
logging; callers connect only to exported ports.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pydrake.systems.framework import Diagram, DiagramBuilder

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
    """

    resultant: FootForceTorqueParams = field(default_factory=FootForceTorqueParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    filter: FilterParams = field(default_factory=FilterParams)
    compensator: CompensatorParams = field(default_factory=CompensatorParams)
    admittance: AdmittanceParams = field(default_factory=AdmittanceParams)
    ik: ComIkParams = field(default_factory=ComIkParams)
    # A baseline estimator in place of the logic estimator's alpha_est (None: the logic one).
    baseline: ImuPiParams | CopIntegralParams | None = None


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
        foot_estimator: the logic estimator that supplies ``alpha_foot`` beside a baseline;
            None without a baseline.
    """

    diagram: Diagram
    resultant: FootForceTorqueResultant
    estimator: LogicTerrainEstimator | ImuPiEstimator | CopIntegralEstimator
    filter: InclinationFilter
    compensator: AttitudeCompensator
    admittance: DiscreteAdmittance
    ik: ComInverseKinematics
    params: ControllerParams
    foot_estimator: LogicTerrainEstimator | None = None  # with a baseline only


#: The controller's exported sensor inputs, in port order: the F/T wrenches (6 each,
#: ``[torque [N m]; force [N]]`` in the sensor frames), the IMU quaternion wxyz (4, pelvis in W)
#: and the link-side joint angles (23, ``JOINT_NAMES`` order) [rad].
SENSOR_INPUTS = ("wrench_left", "wrench_right", "imu_orientation", "q")


def build_controller(params: ControllerParams, actuated_joint_names: list[str],
                     kinematic_plant=None, posture=None, *,
                     break_admittance_tau: bool = False) -> Controller:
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

    Returns:
        A :class:`Controller` whose diagram exports the sensor inputs ``wrench_left``,
        ``wrench_right``, ``imu_orientation``, ``q`` (see :data:`SENSOR_INPUTS`), the output
        ``desired_state`` (``2 len(actuated_joint_names)``: ``[q_d [rad]; v_d [rad/s]]``) and
        every block output as ``<block>.<port>``.
    """
    builder = DiagramBuilder()
    resultant = builder.AddNamedSystem("resultant", FootForceTorqueResultant(params.resultant))
    logic = LogicTerrainEstimator(kinematic_plant, params.estimator)
    foot_estimator = None
    if params.baseline is not None:  # the logic estimator only monitors alpha_foot
        foot_estimator = builder.AddNamedSystem("foot_estimator", logic)
        if isinstance(params.baseline, ImuPiParams):
            estimator = builder.AddNamedSystem("estimator", ImuPiEstimator(params.baseline))
        else:
            estimator = builder.AddNamedSystem("estimator",
                                               CopIntegralEstimator(params.baseline))
        builder.Connect(logic.GetOutputPort("alpha_foot"),
                        estimator.GetInputPort("alpha_foot_in"))
    else:
        estimator = builder.AddNamedSystem("estimator", logic)
    lowpass = builder.AddNamedSystem("filter", InclinationFilter(params.filter))
    compensator = builder.AddNamedSystem("compensator", AttitudeCompensator(params.compensator))
    admittance = builder.AddNamedSystem("admittance", DiscreteAdmittance(params.admittance))
    ik = builder.AddNamedSystem(
        "ik", ComInverseKinematics(actuated_joint_names, params.ik, posture)
    )

    builder.ExportInput(resultant.GetInputPort("wrench_left"), "wrench_left")
    builder.ExportInput(resultant.GetInputPort("wrench_right"), "wrench_right")
    imu_in = builder.ExportInput(logic.GetInputPort("imu_orientation"), "imu_orientation")
    builder.ExportInput(logic.GetInputPort("q"), "q")

    builder.Connect(resultant.GetOutputPort("p_cop"), logic.GetInputPort("p_cop"))
    if isinstance(params.baseline, ImuPiParams):
        builder.ConnectInput(imu_in, estimator.GetInputPort("imu_orientation"))
    elif params.baseline is not None:
        builder.Connect(resultant.GetOutputPort("p_cop"), estimator.GetInputPort("p_cop"))
    builder.Connect(estimator.GetOutputPort("alpha_est"), lowpass.GetInputPort("alpha_est"))
    builder.Connect(lowpass.GetOutputPort("alpha_filter"),
                    compensator.GetInputPort("alpha_filter"))
    builder.Connect(lowpass.GetOutputPort("alpha_filter_dot"),
                    compensator.GetInputPort("alpha_filter_dot"))
    builder.Connect(lowpass.GetOutputPort("alpha_filter"), admittance.GetInputPort("alpha"))
    if break_admittance_tau:
        builder.ExportInput(admittance.GetInputPort("tau"), "admittance.tau")
    else:
        builder.Connect(resultant.GetOutputPort("tau"), admittance.GetInputPort("tau"))
    builder.Connect(compensator.GetOutputPort("q0"), admittance.GetInputPort("q0"))
    builder.Connect(compensator.GetOutputPort("q0_dot"), admittance.GetInputPort("q0_dot"))
    builder.Connect(admittance.GetOutputPort("p_BCom_d"), ik.GetInputPort("p_BCom_d"))
    builder.Connect(compensator.GetOutputPort("R_body"), ik.GetInputPort("R_body"))

    builder.ExportOutput(ik.GetOutputPort("desired_state"), "desired_state")
    blocks = [("resultant", resultant), ("estimator", estimator), ("filter", lowpass),
              ("compensator", compensator), ("admittance", admittance), ("ik", ik)]
    if foot_estimator is not None:
        blocks.append(("foot_estimator", foot_estimator))
    for name, system in blocks:
        for k in range(system.num_output_ports()):
            port = system.get_output_port(k)
            builder.ExportOutput(port, f"{name}.{port.get_name()}")
    diagram = builder.Build()
    diagram.set_name("controller")
    return Controller(diagram, resultant, estimator, lowpass, compensator, admittance, ik, params,
                      foot_estimator)

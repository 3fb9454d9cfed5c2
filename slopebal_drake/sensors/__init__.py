"""Sensors as LeafSystems: foot F/T, pelvis IMU, joint encoders, and evaluation ground truth.

All noise and bias options default to off (see :class:`SensorNoise`); faults can be injected
between the sensors and the controller with :class:`SensorFaultInjector` (see
:mod:`slopebal_drake.sensors.faults`).
:func:`add_sensors` adds and wires all four to a robot-on-board plant.
"""

from __future__ import annotations

from dataclasses import dataclass

from slopebal_drake.sensors.encoders import Encoders
from slopebal_drake.sensors.faults import FAULT_KINDS, FaultInjection, SensorFaultInjector
from slopebal_drake.sensors.force_torque import ForceTorqueSensor
from slopebal_drake.sensors.ground_truth import SUMMARY_FIELDS, SUMMARY_INDEX, GroundTruth
from slopebal_drake.sensors.imu import Imu
from slopebal_drake.sensors.noise import NoiseStream, SensorNoise

__all__ = [
    "FAULT_KINDS",
    "Encoders",
    "FaultInjection",
    "ForceTorqueSensor",
    "GroundTruth",
    "Imu",
    "NoiseStream",
    "SensorFaultInjector",
    "SensorNoise",
    "SensorConfig",
    "Sensors",
    "SUMMARY_FIELDS",
    "SUMMARY_INDEX",
    "add_sensors",
]


@dataclass(frozen=True)
class SensorConfig:
    """Noise and bias of every sensor (None: ideal).

    Attributes:
        ft: F/T noise on ``[torque; force]`` ([N m], [N]).
        imu_orientation: IMU rotation-vector noise [rad].
        imu_angular_velocity: IMU rate noise [rad/s].
        encoder_position: encoder angle noise [rad].
        encoder_velocity: encoder rate noise [rad/s].
        deflection: spring-deflection sensor noise [rad] (series-elastic joints only).
    """

    ft: SensorNoise | None = None
    imu_orientation: SensorNoise | None = None
    imu_angular_velocity: SensorNoise | None = None
    encoder_position: SensorNoise | None = None
    encoder_velocity: SensorNoise | None = None
    deflection: SensorNoise | None = None


@dataclass
class Sensors:
    """The sensor systems added by :func:`add_sensors`."""

    ft: ForceTorqueSensor
    imu: Imu
    encoders: Encoders
    ground_truth: GroundTruth


def add_sensors(builder, handles, config: SensorConfig = SensorConfig()) -> Sensors:
    """Add the F/T, IMU, encoder and ground-truth systems and connect them to the plant.

    Args:
        builder: the DiagramBuilder holding the plant.
        handles: :class:`~slopebal_drake.robot.plant.RobotOnBoard`.
        config: noise options.

    Returns:
        :class:`Sensors` (systems named "ft", "imu", "encoders", "ground_truth").
    """
    plant, robot = handles.plant, handles.robot
    ft = builder.AddNamedSystem("ft", ForceTorqueSensor(plant, robot, config.ft))
    imu = builder.AddNamedSystem(
        "imu", Imu(plant, robot, config.imu_orientation, config.imu_angular_velocity)
    )
    enc = builder.AddNamedSystem(
        "encoders", Encoders(plant, robot, config.encoder_position, config.encoder_velocity,
                             config.deflection)
    )
    gt = builder.AddNamedSystem(
        "ground_truth", GroundTruth(plant, handles.scene_graph, robot, handles.board)
    )
    builder.Connect(plant.get_reaction_forces_output_port(), ft.get_reaction_forces_input_port())
    builder.Connect(plant.get_state_output_port(robot), imu.get_robot_state_input_port())
    builder.Connect(plant.get_state_output_port(robot), enc.get_robot_state_input_port())
    builder.Connect(plant.get_state_output_port(), gt.GetInputPort("plant_state"))
    builder.Connect(plant.get_contact_results_output_port(), gt.GetInputPort("contact_results"))
    return Sensors(ft=ft, imu=imu, encoders=enc, ground_truth=gt)

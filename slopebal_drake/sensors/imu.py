"""Pelvis IMU: orientation and angular velocity in the world."""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from slopebal_drake.robot import model as m
from slopebal_drake.sensors.noise import NoiseStream, SensorNoise


class Imu(LeafSystem):
    """IMU fixed on the pelvis (frame ``imu``, aligned with ``pelvis``; data sheet §5).

    .. pydrake_system::

        name: Imu
        input_ports:
        - robot_state
        output_ports:
        - orientation
        - angular_velocity

    Input ``robot_state``: the plant's state port of the robot instance
    (``[q; v]``, the pelvis floating joint first: quaternion wxyz, position, then joints).

    Outputs:
        ``orientation`` (4): unit quaternion ``[w, x, y, z]`` of ``R_W,imu`` (= ``R_WPelvis``)
        [-], sign chosen with ``w >= 0``.
        ``angular_velocity`` (3): ``w_W,imu`` expressed in ``W`` [rad/s].

    Args:
        plant: finalized MultibodyPlant.
        robot: robot model instance.
        orientation_noise: optional rotation-vector noise/bias (3) [rad], applied in the IMU
            frame (``R_meas = R_true Exp(n)``).
        angular_velocity_noise: optional noise/bias (3) [rad/s].
    """

    def __init__(
        self,
        plant,
        robot,
        orientation_noise: SensorNoise | None = None,
        angular_velocity_noise: SensorNoise | None = None,
    ):
        super().__init__()
        pelvis = plant.GetBodyByName(m.PELVIS_BODY, robot)
        if not pelvis.is_floating_base_body():
            raise ValueError("the pelvis must be the floating base")
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(robot)]
        q0 = min(j.position_start() for j in joints)
        v0 = min(j.velocity_start() for j in joints)
        self._iq = pelvis.floating_positions_start() - q0
        self._iv = plant.num_positions(robot) + pelvis.floating_velocities_start_in_v() - v0
        self._n_rot = NoiseStream(orientation_noise, 3, stream=0)
        self._n_w = NoiseStream(angular_velocity_noise, 3, stream=1)
        n = plant.num_positions(robot) + plant.num_velocities(robot)
        self._x = self.DeclareVectorInputPort("robot_state", n)
        # The outputs depend on the state input, and on time only through the noise.
        rot, rate = {self._x.ticket()}, {self._x.ticket()}
        if not self._n_rot.off:
            rot.add(self.time_ticket())
        if not self._n_w.off:
            rate.add(self.time_ticket())
        self.DeclareVectorOutputPort("orientation", BasicVector(4), self._orientation,
                                     prerequisites_of_calc=rot)
        self.DeclareVectorOutputPort("angular_velocity", BasicVector(3), self._angular_velocity,
                                     prerequisites_of_calc=rate)

    def get_robot_state_input_port(self):
        """Connect to ``plant.get_state_output_port(robot)``."""
        return self._x

    def _orientation(self, context, output):
        quat = self._x.Eval(context)[self._iq : self._iq + 4]
        quat = quat / math.sqrt(float(quat @ quat))
        if not self._n_rot.off:
            n = self._n_rot.sample(context.get_time())
            angle = np.linalg.norm(n)
            if angle > 0.0:
                from pydrake.common.eigen_geometry import AngleAxis

                R = RotationMatrix(Quaternion(quat)) @ RotationMatrix(AngleAxis(angle, n / angle))
                quat = R.ToQuaternion().wxyz()
        if quat[0] < 0.0:
            quat = -quat
        output.SetFromVector(quat)

    def _angular_velocity(self, context, output):
        w = self._x.Eval(context)[self._iv : self._iv + 3]
        if not self._n_w.off:
            w = w + self._n_w.sample(context.get_time())
        output.SetFromVector(w)

"""Joint encoders: link-side joint positions and velocities."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from slopebal_drake.robot import model as m
from slopebal_drake.sensors.noise import NoiseStream, SensorNoise


class Encoders(LeafSystem):
    """Link-side joint encoders of the 23 joints, :data:`~model.JOINT_NAMES` order.

    For a series-elastic joint the link-side angle is the motor angle plus the spring
    deflection (``q(J_motor) + q(J)``); for a rigid joint it is ``q(J)``.

    .. pydrake_system::

        name: Encoders
        input_ports:
        - robot_state
        output_ports:
        - q
        - v
        - deflection

    Input ``robot_state``: the plant's state port of the robot instance.

    Outputs ``q`` (23) [rad] and ``v`` (23) [rad/s], link-side, ``JOINT_NAMES`` order, and
    ``deflection`` (23) [rad]: each spring's deflection ``q_link - q_motor`` (COMAN's motor- and
    link-side position sensors, ``coman_datasheet.md``), 0 at a rigid joint (which has no
    spring to measure, so no noise either).  Only the opt-in
    :class:`~slopebal_drake.systems.spring_sag_compensator.SpringSagCompensator` reads it.

    Args:
        plant: finalized MultibodyPlant.
        robot: robot model instance.
        position_noise: optional noise/bias on ``q`` [rad].
        velocity_noise: optional noise/bias on ``v`` [rad/s].
        deflection_noise: optional noise/bias on ``deflection`` [rad], series-elastic joints.
    """

    def __init__(
        self,
        plant,
        robot,
        position_noise: SensorNoise | None = None,
        velocity_noise: SensorNoise | None = None,
        deflection_noise: SensorNoise | None = None,
    ):
        super().__init__()
        self._map = m.LinkSideMap(plant, robot)
        self._nq = plant.num_positions(robot)
        n = self._nq + plant.num_velocities(robot)
        self._n_q = NoiseStream(position_noise, m.NUM_JOINTS, stream=0)
        self._n_v = NoiseStream(velocity_noise, m.NUM_JOINTS, stream=1)
        self._n_d = NoiseStream(deflection_noise, m.NUM_JOINTS, stream=2)
        self._sea = self._map.motor_q >= 0  # the joints with a spring (and its sensor)
        self._x = self.DeclareVectorInputPort("robot_state", n)
        # The outputs depend on the state input, and on time only through the noise.
        pos, vel = {self._x.ticket()}, {self._x.ticket()}
        if not self._n_q.off:
            pos.add(self.time_ticket())
        if not self._n_v.off:
            vel.add(self.time_ticket())
        deflection = {self._x.ticket()}
        if not self._n_d.off:
            deflection.add(self.time_ticket())
        self.DeclareVectorOutputPort("q", BasicVector(m.NUM_JOINTS), self._q,
                                     prerequisites_of_calc=pos)
        self.DeclareVectorOutputPort("v", BasicVector(m.NUM_JOINTS), self._v,
                                     prerequisites_of_calc=vel)
        self.DeclareVectorOutputPort("deflection", BasicVector(m.NUM_JOINTS), self._deflection,
                                     prerequisites_of_calc=deflection)

    def get_robot_state_input_port(self):
        """Connect to ``plant.get_state_output_port(robot)``."""
        return self._x

    def _q(self, context, output):
        x = self._x.Eval(context)
        q = self._map.joint_positions(x[: self._nq])
        if not self._n_q.off:
            q = q + self._n_q.sample(context.get_time())
        output.SetFromVector(q)

    def _deflection(self, context, output):
        d = self._map.spring_deflections(self._x.Eval(context)[: self._nq])
        if not self._n_d.off:
            d = d + np.where(self._sea, self._n_d.sample(context.get_time()), 0.0)
        output.SetFromVector(d)

    def _v(self, context, output):
        x = self._x.Eval(context)
        v = self._map.joint_velocities(x[self._nq :])
        if not self._n_v.off:
            v = v + self._n_v.sample(context.get_time())
        output.SetFromVector(v)

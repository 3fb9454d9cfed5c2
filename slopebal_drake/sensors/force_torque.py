"""Six-axis foot force/torque sensors from the weld joints' reaction forces."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from slopebal_drake.robot import model as m
from slopebal_drake.sensors.noise import NoiseStream, SensorNoise


class ForceTorqueSensor(LeafSystem):
    """Left and right ankle F/T sensors (data sheet §5: 0.065 m below the ankle joint).

    .. pydrake_system::

        name: ForceTorqueSensor
        input_ports:
        - reaction_forces
        output_ports:
        - wrench_left
        - wrench_right

    Input ``reaction_forces``: the plant's reaction-forces port (list of SpatialForce, one per
    joint). The reaction at weld joint ``<s>_ft_joint`` (parent ``<s>_ft_sensor``, child
    ``<s>_foot``) is the force on the foot from the leg, at the joint's child frame, which is
    the sensor frame ``S`` (origin at the sensor, axes of the ankle link).

    Outputs ``wrench_left``, ``wrench_right`` (6 each): ``[torque (3) [N m]; force (3) [N]]``,
    the wrench that the foot (below the sensor) exerts on the leg (above it), about the sensor
    origin, expressed in ``S``: the negated reaction. Standing still on level ground
    ``f_z > 0`` and the two ``f_z`` sum to the weight above the sensors.

    With the plant's default sampled output ports the reading is that of the last completed
    plant step (zero before the first step).

    Args:
        plant: finalized MultibodyPlant.
        robot: robot model instance.
        noise: optional noise/bias on the 6 components (seeded; the right sensor uses stream 1).
    """

    def __init__(self, plant, robot, noise: SensorNoise | None = None):
        super().__init__()
        self._joint = [int(plant.GetJointByName(n, robot).index()) for n in m.FT_JOINTS]
        self._noise = [NoiseStream(noise, 6, stream=i) for i in range(2)]
        self._rf = self.DeclareAbstractInputPort(
            "reaction_forces", AbstractValue.Make([SpatialForce()])
        )
        # Converting the reaction-force list to Python costs ~1 us per joint: do it once per
        # new input for both sensors (a cache entry), and let the outputs depend on the input
        # only (and on time when there is noise), not on every source.
        prerequisites = {self._rf.ticket()}
        if not all(n.off for n in self._noise):
            prerequisites.add(self.time_ticket())
        self._both = self.DeclareCacheEntry(
            "both wrenches [left (6); right (6)]",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(12)),
                          calc=self._calc_both),
            prerequisites,
        )
        self.DeclareVectorOutputPort("wrench_left", BasicVector(6), self._left,
                                     prerequisites_of_calc={self._both.ticket()})
        self.DeclareVectorOutputPort("wrench_right", BasicVector(6), self._right,
                                     prerequisites_of_calc={self._both.ticket()})

    def get_reaction_forces_input_port(self):
        """Connect to ``plant.get_reaction_forces_output_port()``."""
        return self._rf

    def _calc_both(self, context, value):
        forces = self._rf.Eval(context)
        w = np.empty(12)
        t = context.get_time()
        for side in (0, 1):
            F = forces[self._joint[side]]
            k = 6 * side
            w[k : k + 3] = F.rotational()
            w[k + 3 : k + 6] = F.translational()
            w[k : k + 6] *= -1.0
            if not self._noise[side].off:
                w[k : k + 6] += self._noise[side].sample(t)
        value.set_value(w)

    def _wrench(self, context, side: int) -> np.ndarray:
        return self._both.Eval(context)[6 * side : 6 * side + 6]

    def _left(self, context, output):
        output.SetFromVector(self._wrench(context, 0))

    def _right(self, context, output):
        output.SetFromVector(self._wrench(context, 1))

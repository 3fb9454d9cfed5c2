"""Sensing latency: the controller's sensor signals delayed by a whole number of periods.

Used by :func:`slopebal_drake.diagram.build_diagram` when a scenario sets
``sensors.latency_s`` (robustness studies): every signal the controller reads (both F/T wrenches,
the IMU orientation, the joint angles) reaches it ``steps`` controller periods late.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem


class SensorDelay(LeafSystem):
    r"""A pure delay of ``steps`` periods ``T`` on several named vector signals.

    .. pydrake_system::

        name: SensorDelay
        input_ports:
        - <name> (one per signal)
        output_ports:
        - <name> (one per signal)

    Output ``<name>`` at ``t`` is the input sampled ``steps`` periods earlier (a shift register
    of ``steps`` samples updated every ``T`` from t = 0; no direct feedthrough).  An
    initialization event (``Simulator.Initialize``) fills the whole register with the input, so
    the controller first sees the initial readings held, not zeros (a zero quaternion or a zero
    force would be a sensor fault).  Each output has its input's size and units.

    Args:
        sizes: ``{name: size}`` of the signals, in port order.
        steps: delay in periods (>= 1) [-].
        period: ``T`` [s] (``controller.period_s`` in :func:`slopebal_drake.diagram.build_diagram`).

    Raises:
        ValueError: ``steps < 1``.
    """

    def __init__(self, sizes: dict[str, int], steps: int, period: float):
        super().__init__()
        if steps < 1:
            raise ValueError(f"SensorDelay: steps must be >= 1 (got {steps})")
        self.steps, self.period = int(steps), float(period)
        self._names = tuple(sizes)
        self._inputs, self._states = [], []
        for name, size in sizes.items():
            self._inputs.append(self.DeclareVectorInputPort(name, size))
            index = self.DeclareDiscreteState(BasicVector(np.zeros(size * self.steps)))
            self._states.append((index, size))
            self.DeclareVectorOutputPort(name, size, self._output(index, size),
                                         prerequisites_of_calc={self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._shift)
        self.DeclareInitializationDiscreteUpdateEvent(self._fill)

    @staticmethod
    def _output(index, size):
        def calc(context, output):  # the oldest sample
            output.SetFromVector(context.get_discrete_state(index).CopyToVector()[:size])
        return calc

    def _fill(self, context, discrete_state):
        for port, (index, _) in zip(self._inputs, self._states, strict=True):
            discrete_state.get_mutable_vector(index).set_value(
                np.tile(port.Eval(context), self.steps))

    def _shift(self, context, discrete_state):
        for port, (index, size) in zip(self._inputs, self._states, strict=True):
            x = context.get_discrete_state(index).CopyToVector()
            discrete_state.get_mutable_vector(index).set_value(
                np.concatenate([x[size:], port.Eval(context)]))

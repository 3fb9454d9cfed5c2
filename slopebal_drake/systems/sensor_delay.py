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
    initialization event (``Simulator.Initialize``) fills the whole register with the input,
    and the first update after the initial instant fills it again with the input then, so the
    controller first sees a reading held, not zeros (a zero quaternion or a zero force would be
    a sensor fault): the F/T sensors read the plant's sampled reaction forces, which are zero
    until its first step, so the initial fill alone held zero wrenches for ``steps`` ticks.
    From ``(steps + 2) T`` on the output is the pure delay.  Each output has its input's size
    and units.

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
        # [primed (0 or 1), initial time [s]]: whether the refill after the initial instant
        # has happened.
        self._primed = self.DeclareDiscreteState(BasicVector(np.zeros(2)))
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._shift)
        self.DeclareInitializationDiscreteUpdateEvent(self._fill)

    def fill(self, context, readings) -> None:
        """Set the register to ``readings`` (one vector per input port, in port order) held
        for the whole delay, and mark the refill done, as for a diagram whose state is copied
        from an equilibrium rather than initialized."""
        for value, (index, size) in zip(readings, self._states, strict=True):
            value = np.asarray(value, float).reshape(-1)
            if value.size != size:
                raise ValueError(f"SensorDelay.fill: reading of size {value.size} for a "
                                 f"{size}-signal")
            context.SetDiscreteState(index, np.tile(value, self.steps))
        context.SetDiscreteState(self._primed, [1.0, context.get_time()])

    @staticmethod
    def _output(index, size):
        def calc(context, output):  # the oldest sample
            output.SetFromVector(context.get_discrete_state(index).CopyToVector()[:size])
        return calc

    def _fill(self, context, discrete_state):
        for port, (index, _) in zip(self._inputs, self._states, strict=True):
            discrete_state.get_mutable_vector(index).set_value(
                np.tile(port.Eval(context), self.steps))
        discrete_state.get_mutable_vector(self._primed).set_value([0.0, context.get_time()])

    def _shift(self, context, discrete_state):
        primed, t0 = context.get_discrete_state(self._primed).CopyToVector()
        refill = not primed and context.get_time() > t0
        for port, (index, size) in zip(self._inputs, self._states, strict=True):
            u = port.Eval(context)
            if refill:
                discrete_state.get_mutable_vector(index).set_value(np.tile(u, self.steps))
            else:
                x = context.get_discrete_state(index).CopyToVector()
                discrete_state.get_mutable_vector(index).set_value(np.concatenate([x[size:], u]))
        if refill:
            discrete_state.get_mutable_vector(self._primed).set_value([1.0, t0])

"""Sensor fault injection: a pass-through between the sensors and the controller (issue 8).

A :class:`FaultInjection` describes one fault on one sensor signal during a time window;
:class:`SensorFaultInjector` passes the controller's sensor signals (the four it always reads,
and the springs' deflections when the spring-sag compensation reads them) through unchanged
except while a fault is active.  Faults are deterministic: a ``noise`` burst is drawn from
``(seed, k)``, ``k`` the sample index, like :class:`~slopebal_drake.sensors.noise.NoiseStream`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from slopebal_drake.robot import model as m

#: The controller's sensor signals and their sizes (``docs/design.md``, controller inputs):
#: the four it always reads, and ``deflection`` (each joint's spring deflection, rad), which it
#: reads only with the spring-sag compensation (``ControllerParams.sag``).
SIGNALS = {"wrench_left": 6, "wrench_right": 6, "imu_orientation": 4, "q": m.NUM_JOINTS,
           "deflection": m.NUM_JOINTS}

#: The signals every controller reads (an injector's default ports).
ALWAYS_READ = ("wrench_left", "wrench_right", "imu_orientation", "q")

#: ``dropout``: the selected components read zero; ``spike``: ``magnitude`` is added to them;
#: ``nan`` / ``inf``: they read NaN / +inf; ``noise``: white Gaussian noise of standard
#: deviation ``magnitude`` is added (seeded).
FAULT_KINDS = ("dropout", "spike", "nan", "inf", "noise")

_EPS = 1e-9  # [s], so that a window [start, start + duration) holds its grid samples exactly


@dataclass(frozen=True)
class FaultInjection:
    """One fault on one sensor signal, active for ``start <= t < start + duration``.

    Attributes:
        signal: ``wrench_left``, ``wrench_right``, ``imu_orientation``, ``q`` or
            ``deflection`` (see :data:`SIGNALS`).
        kind: one of :data:`FAULT_KINDS`.
        start: window start [s].
        duration: window length [s] (the default, 1 ms, is one controller sample).
        magnitude: the spike's added value, or the noise's standard deviation (signal units).
        components: indices of the affected components (empty: all of them).  For a wrench,
            0-2 are the torque, 3-5 the force (5 = ``f_z``).
        seed: random seed of a ``noise`` burst.
        period: sample period of a ``noise`` burst [s] (held within a period).
    """

    signal: str
    kind: str
    start: float
    duration: float = 1e-3
    magnitude: float = 0.0
    components: tuple[int, ...] = ()
    seed: int = 0
    period: float = 1e-3

    def __post_init__(self):
        if self.signal not in SIGNALS:
            raise ValueError(f"FaultInjection.signal must be one of {', '.join(SIGNALS)} "
                             f"(got {self.signal!r})")
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"FaultInjection.kind must be one of {', '.join(FAULT_KINDS)} "
                             f"(got {self.kind!r})")
        for name in ("start", "duration", "magnitude", "period"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"FaultInjection.{name} must be finite "
                                 f"(got {getattr(self, name)})")
        if self.start < 0:
            raise ValueError(f"FaultInjection.start must be >= 0 s (got {self.start})")
        if not self.duration > 0:
            raise ValueError(f"FaultInjection.duration must be > 0 s (got {self.duration})")
        if not self.period > 0:
            raise ValueError(f"FaultInjection.period must be > 0 s (got {self.period})")
        size = SIGNALS[self.signal]
        components = tuple(self.components)
        if any(isinstance(i, bool) or not isinstance(i, int | np.integer) or not 0 <= i < size
               for i in components):
            raise ValueError(f"FaultInjection.components must be indices in [0, {size - 1}] "
                             f"for {self.signal} (got {list(self.components)})")
        object.__setattr__(self, "components", tuple(int(i) for i in components))

    def active(self, t: float) -> bool:
        """True while the fault is applied at time ``t`` [s]."""
        return self.start - _EPS <= t < self.start + self.duration - _EPS

    def apply(self, t: float, value: np.ndarray) -> np.ndarray:
        """``value`` (the true reading) with this fault applied, if active at ``t``."""
        if not self.active(t):
            return value
        out = np.array(value, dtype=float)
        idx = list(self.components) if self.components else slice(None)
        if self.kind == "dropout":
            out[idx] = 0.0
        elif self.kind == "spike":
            out[idx] += self.magnitude
        elif self.kind == "nan":
            out[idx] = math.nan
        elif self.kind == "inf":
            out[idx] = math.inf
        else:  # noise
            k = int(round(t / self.period))
            n = np.random.default_rng([self.seed, k]).standard_normal(out.size)
            out[idx] += self.magnitude * n[idx]
        return out


class SensorFaultInjector(LeafSystem):
    """Passes the controller's sensor signals through, applying the given faults.

    .. pydrake_system::

        name: SensorFaultInjector
        input_ports:
        - wrench_left
        - wrench_right
        - imu_orientation
        - q
        - deflection (with "deflection" in signals)
        output_ports:
        - wrench_left
        - wrench_right
        - imu_orientation
        - q
        - deflection (with "deflection" in signals)
        - active

    Each output has its input's name and size (:data:`SIGNALS`) and equals it, with the faults
    of that signal applied in the order given (direct feedthrough, no state).  Output
    ``active`` (1) is the number of faults active at the current time.

    Args:
        faults: the :class:`FaultInjection` list (empty: a pure pass-through).
        signals: the signals passed through, in port order (names of :data:`SIGNALS`;
            default :data:`ALWAYS_READ`).  A fault on a signal not passed through is refused.
    """

    def __init__(self, faults=(), signals=ALWAYS_READ):
        super().__init__()
        self.faults = tuple(faults)
        self.signals = tuple(signals)
        for name in self.signals:
            if name not in SIGNALS:
                raise ValueError(f"SensorFaultInjector.signals must be names from "
                                 f"{', '.join(SIGNALS)} (got {name!r})")
        for f in self.faults:
            if not isinstance(f, FaultInjection):
                raise TypeError("faults must be FaultInjection instances")
            if f.signal not in self.signals:
                raise ValueError(f"FaultInjection.signal {f.signal!r} is not read by this "
                                 f"controller (it reads {', '.join(self.signals)})")
        for name in self.signals:
            size = SIGNALS[name]
            port = self.DeclareVectorInputPort(name, size)
            self.DeclareVectorOutputPort(
                name, BasicVector(size),
                lambda context, output, port=port, name=name: self._pass(context, output,
                                                                           port, name),
                prerequisites_of_calc={port.ticket(), self.time_ticket()},
            )
        self.DeclareVectorOutputPort("active", BasicVector(1), self._active,
                                     prerequisites_of_calc={self.time_ticket()})

    def _pass(self, context, output, port, name):
        t = context.get_time()
        value = port.Eval(context)
        for f in self.faults:
            if f.signal == name:
                value = f.apply(t, value)
        output.SetFromVector(value)

    def _active(self, context, output):
        t = context.get_time()
        output.SetFromVector([float(sum(f.active(t) for f in self.faults))])

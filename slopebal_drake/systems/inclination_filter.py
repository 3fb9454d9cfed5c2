"""First-order low-pass filter of the inclination estimate, and the rate of its output."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from ._faults import all_finite, constants, scalar_value
from ._params import as_pair, check_positive, set_frozen

_OWNER = "FilterParams"


@dataclass(frozen=True)
class FilterParams:
    """Parameters of :class:`InclinationFilter`.

    ``cutoff_hz`` must satisfy ``0 < cutoff_hz < 1 / (2 T)`` (the Nyquist frequency), else
    ``ValueError`` naming the field.  ``cutoff_hz`` is the paper's (Sec. III); ``T``,
    ``alpha_filter_init`` and ``fault_monitor`` are this project's choices.
    """

    cutoff_hz: float = 8.0  # -3 dB cutoff [Hz], paper Sec. III
    T: float = 1e-3  # sampling period [s]; COMAN's 1 kHz loop (not in the paper, paper_notes.md)
    # initial output y(0) = y(-1), [x, y] [rad]; flat ground (project choice)
    alpha_filter_init: tuple[float, float] = (0.0, 0.0)
    # Add the fault monitor (a second discrete state group and the ports fault, fault_count);
    # off by default (one state group, for Linearize); the closed loop turns it on.
    fault_monitor: bool = False

    def __post_init__(self):
        if not isinstance(self.fault_monitor, bool):
            raise ValueError(
                f"{_OWNER}.fault_monitor must be true or false (got {self.fault_monitor!r})"
            )
        set_frozen(self, "T", check_positive(_OWNER, "T", self.T))
        nyquist = 0.5 / self.T
        try:
            fc = float(self.cutoff_hz)
        except (TypeError, ValueError):
            fc = math.nan  # the range error below names the field
        if not (math.isfinite(fc) and 0.0 < fc < nyquist):
            raise ValueError(
                f"{_OWNER}.cutoff_hz must be in (0, {nyquist:g}) Hz, below the Nyquist "
                f"frequency 1/(2 T) for T = {self.T:g} s (got {self.cutoff_hz!r})"
            )
        set_frozen(self, "cutoff_hz", fc)
        set_frozen(
            self, "alpha_filter_init", as_pair(_OWNER, "alpha_filter_init", self.alpha_filter_init)
        )

    @property
    def pole(self) -> float:
        """The discrete pole ``a = exp(-2 pi f_c T)``."""
        return math.exp(-2.0 * math.pi * self.cutoff_hz * self.T)


@TemplateSystem.define("InclinationFilter_")
def InclinationFilter_(T):
    """Scalar-type template of :class:`InclinationFilter`."""

    class Impl(LeafSystem_[T]):
        r"""Discrete first-order low-pass filter of ``alpha^est``, and its output's rate.

        .. pydrake_system::

            name: InclinationFilter
            input_ports:
            - alpha_est
            output_ports:
            - alpha_filter
            - alpha_filter_dot
            - fault (with params.fault_monitor)
            - fault_count (with params.fault_monitor)

        Input port: ``alpha_est`` (2): ``[alpha_x, alpha_y]`` [rad], the inclination of B
        relative to W in eq. (19)'s convention (from :class:`LogicTerrainEstimator`).

        Output ports (functions of the discrete state: no direct feedthrough):

        - ``alpha_filter`` (2): filtered inclination ``y`` = ``alpha^filter`` of eq. (22),
          ``[x, y]`` [rad].
        - ``alpha_filter_dot`` (2): its rate [rad/s], the backward difference of the output
          sequence, ``(y(n) - y(n-1)) / T``: exactly the derivative the output shows.
        - ``fault`` (1), only with ``params.fault_monitor``: 1 if the last step's input was not
          finite, else 0.
        - ``fault_count`` (1), only with ``params.fault_monitor``: number of such steps [-].

        The filter has no equation number in the paper (Sec. II-B: "its filtered data
        alpha^filter"; Sec. III: cutoff 8 Hz).  Discretisation (the paper gives only the
        cutoff): the zero-order-hold equivalent of ``w_c / (s + w_c)``, ``w_c = 2 pi f_c``,
        which is, per step of period ``T``::

            a = exp(-w_c T)
            y(n+1) = a y(n) + (1 - a) u(n)           H(z) = (1 - a) z^-1 / (1 - a z^-1)

        Its gain at the cutoff is ``(1 - a) / |1 - a exp(-j w_c T)|``: -3.009 dB at 8 Hz and
        T = 1 ms (the continuous filter's -3.010 dB), with unit DC gain; the one-sample delay
        is the "output = state" rule of the stateful blocks.  State (one group of 4):
        ``[y(n) (2), y(n-1) (2)]``, initially both ``params.alpha_filter_init`` (zero rate);
        :meth:`set_initial_state` sets it per context.

        Faults (issue 8): a step whose input is NaN or inf leaves the state unchanged, so both
        outputs hold their last valid values.  With ``params.fault_monitor`` a second discrete
        state group ``[fault, fault_count]`` records it (off by default: the filter alone stays
        a difference-equation system, one state group, for Drake's ``Linearize``).

        Args:
            params: :class:`FilterParams` (default: 8 Hz at T = 1 ms).
        """

        def _construct(self, params: FilterParams | None = None, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self.params = FilterParams() if params is None else params
            if not isinstance(self.params, FilterParams):
                raise TypeError("params must be a FilterParams")
            p = self.params
            self._a = p.pole
            self._u = self.DeclareVectorInputPort("alpha_est", 2)
            x0 = np.array([*p.alpha_filter_init, *p.alpha_filter_init])
            self._state_index = self.DeclareDiscreteState(BasicVector_[T](x0))
            if p.fault_monitor:
                self._fault_index = self.DeclareDiscreteState(BasicVector_[T](np.zeros(2)))
            self.DeclarePeriodicDiscreteUpdateEvent(p.T, 0.0, self._update)
            state = {self.xd_ticket()}
            self._y = self.DeclareVectorOutputPort(
                "alpha_filter", 2, self._calc_y, prerequisites_of_calc=state
            )
            self._y_dot = self.DeclareVectorOutputPort(
                "alpha_filter_dot", 2, self._calc_y_dot, prerequisites_of_calc=state
            )
            if p.fault_monitor:
                self._fault = self.DeclareVectorOutputPort(
                    "fault", 1, self._calc_fault, prerequisites_of_calc=state
                )
                self._fault_count = self.DeclareVectorOutputPort(
                    "fault_count", 1, self._calc_fault_count, prerequisites_of_calc=state
                )

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, converter=converter)

        def get_alpha_est_input_port(self):
            return self._u

        def get_alpha_filter_output_port(self):
            return self._y

        def get_alpha_filter_dot_output_port(self):
            return self._y_dot

        def get_fault_output_port(self):
            """The fault flag (only with ``params.fault_monitor``)."""
            return self._fault

        def get_fault_count_output_port(self):
            """The fault count (only with ``params.fault_monitor``)."""
            return self._fault_count

        def set_initial_state(self, context, alpha_filter, alpha_filter_prev=None):
            """Set ``y(n)`` and ``y(n-1)`` (default: equal to ``y(n)``, zero rate) [rad]."""
            y = np.asarray(alpha_filter).reshape(2)
            y_prev = y if alpha_filter_prev is None else np.asarray(alpha_filter_prev).reshape(2)
            context.SetDiscreteState(self._state_index, np.concatenate([y, y_prev]))

        def _update_float(self, context, discrete_state):
            """:meth:`_update` for floats, with Python floats (same expressions)."""
            y0, y1, _, _ = context.get_discrete_state(self._state_index).get_value().tolist()
            u0, u1 = self._u.Eval(context).tolist()
            faulty = not (math.isfinite(u0) and math.isfinite(u1))
            if not faulty:
                a = self._a
                new = [a * y0 + (1.0 - a) * u0, a * y1 + (1.0 - a) * u1, y0, y1]
                discrete_state.get_mutable_vector(self._state_index).set_value(new)
            else:  # hold both outputs
                discrete_state.get_mutable_vector(self._state_index).set_value(
                    context.get_discrete_state(self._state_index).get_value()
                )
            if self.params.fault_monitor:
                count = float(context.get_discrete_state(self._fault_index).get_value()[1])
                discrete_state.get_mutable_vector(self._fault_index).set_value(
                    [float(faulty), count + float(faulty)]
                )

        def _update(self, context, discrete_state):
            if T is float:
                self._update_float(context, discrete_state)
                return
            x = context.get_discrete_state(self._state_index).CopyToVector()
            u = self._u.Eval(context)
            faulty = not all_finite(u)
            if not faulty:
                y = self._a * x[0:2] + (1.0 - self._a) * u
                discrete_state.get_mutable_vector(self._state_index).set_value(
                    np.concatenate([y, x[0:2]])
                )
            else:  # hold both outputs
                discrete_state.get_mutable_vector(self._state_index).set_value(x)
            if self.params.fault_monitor:
                count = scalar_value(context.get_discrete_state(self._fault_index)[1])
                discrete_state.get_mutable_vector(self._fault_index).set_value(
                    constants(T, [float(faulty), count + float(faulty)])
                )

        def _calc_y(self, context, output):
            output.SetFromVector(context.get_discrete_state(self._state_index).CopyToVector()[0:2])

        def _calc_y_dot(self, context, output):
            if T is float:
                y0, y1, p0, p1 = context.get_discrete_state(self._state_index).get_value().tolist()
                output.SetFromVector([(y0 - p0) / self.params.T, (y1 - p1) / self.params.T])
                return
            x = context.get_discrete_state(self._state_index).CopyToVector()
            output.SetFromVector((x[0:2] - x[2:4]) / self.params.T)

        def _calc_fault(self, context, output):
            output.SetFromVector(context.get_discrete_state(self._fault_index).CopyToVector()[0:1])

        def _calc_fault_count(self, context, output):
            output.SetFromVector(context.get_discrete_state(self._fault_index).CopyToVector()[1:2])

    return Impl


#: The float instantiation; ``InclinationFilter(params)``.
InclinationFilter = InclinationFilter_[None]

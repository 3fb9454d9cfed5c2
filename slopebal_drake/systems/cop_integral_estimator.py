"""Baseline ``cop_integral``: integral of the COP error compensates pitch and roll.

The paper's related work (its references [10], [11]) adapts the posture to the terrain from the
feet's force sensing: on a slope, a body kept perpendicular to the feet puts the COM ahead of
(or behind, beside) the ankles, the COP shifts toward the lower edge, and the integral of the
COP error leans the body back until the COP returns to its reference, compensating the
terrain's pitch and roll.  An integrator needs anti-windup: the COP also moves under any push
or sway, and saturates at the support polygon's edge.

Here the compensating angles are expressed as an inclination estimate ``alpha_est`` ``[x, y]``
so that the block replaces
:class:`~slopebal_drake.systems.logic_terrain_estimator.LogicTerrainEstimator` in the
controller (same filter, attitude compensator and admittance downstream).

Signs (``docs/design.md``): a board pitch ``alpha_y > 0`` lowers the front edge and, with the
body perpendicular to the feet, moves the COP forward (``x_cop > 0``); a roll ``alpha_x > 0``
moves it to the right (``y_cop < 0``).  So ``alpha_y`` integrates ``+x_cop`` and ``alpha_x``
integrates ``-y_cop``; with the estimate equal to the inclination the compensator puts the COM
above B's origin and the COP back at the reference: the integral's equilibrium.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from ._params import as_pair, check_positive, set_frozen

_OWNER = "CopIntegralParams"


@dataclass(frozen=True)
class CopIntegralParams:
    """Parameters of :class:`CopIntegralEstimator`; two-axis values ``[x, y]``.

    Checked on construction (``ValueError`` naming the field): ``K_i >= 0``,
    ``error_limit > 0``, ``0 < limit <= pi / 2``, ``T > 0``.  The references give no numbers;
    the defaults are this project's choice, measured on the simulated robot (Experiment II's
    controller, board ramping to -10 deg at 2 deg/s): the COP moves about 0.75 m per rad of
    uncompensated slope (measured; less than a rigid static lean against the admittance's
    spring would give, 0.53 m (1 + m g l / K_d^y) = 1.3 m/rad, the springs and feet taking
    part), but leaning the COM first moves the COP the other way, so the loop must stay well
    below the admittance's sway: ``K_i = 2 rad/(m s)`` oscillates with growing amplitude and
    the robot falls before the board moves, 1.0 is lightly damped (period about 2 s), 0.5 is
    well damped (the estimate lags the 2 deg/s ramp by about 2 deg).  Default 0.6.  The error
    saturation bounds the estimate's rate to ``K_i error_limit`` (2.75 deg/s by default).
    """

    K_i: tuple[float, float] = (0.6, 0.6)  # integral gain [rad/(m s)]
    cop_ref: tuple[float, float] = (0.0, 0.0)  # COP reference [x, y] in B [m]
    error_limit: float = 0.08  # |COP error| used by the integral, saturated [m]
    limit: float = math.radians(30.0)  # |alpha_est| bound, anti-windup [rad]
    T: float = 1e-3  # update period [s]; the controller period (the scenario sets it)

    def __post_init__(self):
        pair = as_pair(_OWNER, "K_i", self.K_i)
        for axis, v in zip("xy", pair, strict=True):
            if v < 0:
                raise ValueError(f"{_OWNER}.K_i[{axis}] must be >= 0 (got {v})")
        set_frozen(self, "K_i", pair)
        set_frozen(self, "cop_ref", as_pair(_OWNER, "cop_ref", self.cop_ref))
        set_frozen(self, "error_limit", check_positive(_OWNER, "error_limit", self.error_limit))
        set_frozen(self, "T", check_positive(_OWNER, "T", self.T))
        lim = check_positive(_OWNER, "limit", self.limit)
        if lim > math.pi / 2:
            raise ValueError(f"{_OWNER}.limit must be in (0, pi/2] rad (got {self.limit!r})")
        set_frozen(self, "limit", lim)


class CopIntegralEstimator(LeafSystem):
    r"""Integral of the COP error as the inclination estimate (baseline ``cop_integral``).

    .. pydrake_system::

        name: CopIntegralEstimator
        input_ports:
        - p_cop
        - alpha_foot_in
        output_ports:
        - alpha_est
        - alpha_foot
        - gate
        - fault
        - fault_count

    Input ports:

    - ``p_cop`` (2): ``[x_cop, y_cop]`` in B [m] (from :class:`FootForceTorqueResultant`).
    - ``alpha_foot_in`` (2): the feet's inclination, eq. (19) [rad], from a logic estimator; only
      copied to ``alpha_foot`` (monitoring), so that this block has the logic estimator's ports.

    Output ports (all but ``alpha_foot`` are the state, one period of delay; ``alpha_foot`` is
    direct feedthrough of ``alpha_foot_in``):

    - ``alpha_est`` (2): the compensating angles ``[x, y]`` [rad], used as the inclination of
      B relative to W (eq. 19's convention).
    - ``alpha_foot`` (2): ``alpha_foot_in`` [rad].
    - ``gate`` (1): 1 if both axes integrated freely at the last step, 0 if the anti-windup
      clamp bounded one at ``+-limit`` or the step was a fault [-].
    - ``fault`` (1): 1 if the last step's COP was not finite, else 0; ``fault_count`` (1): the
      number of such steps [-].  (Only ``p_cop`` is checked, not ``alpha_foot_in``.)

    Equations, at step ``i``::

        e(i) = clip([-(y_cop - y_ref), x_cop - x_ref], -error_limit, error_limit)
        c    = alpha_est(i-1) + K_i T e(i)
        alpha_est(i) = clip(c, -limit, limit)     per axis (clamping anti-windup)

    Choices made (the references give the principle, not the numbers): a pure integral (no
    proportional term: the admittance already reacts to the COP through the F/T torque, and a
    proportional path would fight it); the error saturated at ``error_limit`` so that a short
    push that drives the COP to the polygon's edge winds the integral up by at most
    ``K_i error_limit`` rad/s; clamping at ``limit`` (the integrator is the output, so a clamp
    is exact conditional integration).  State (group of 4): ``[alpha_est (2), gate,
    fault_count]``, zero initially (flat), plus ``fault`` (group of 1).  A non-finite COP holds
    the estimate and counts a fault.

    Args:
        params: :class:`CopIntegralParams`.
    """

    def __init__(self, params: CopIntegralParams | None = None):
        super().__init__()
        self.params = CopIntegralParams() if params is None else params
        if not isinstance(self.params, CopIntegralParams):
            raise TypeError("params must be a CopIntegralParams")
        self._p_cop = self.DeclareVectorInputPort("p_cop", 2)
        self._foot_in = self.DeclareVectorInputPort("alpha_foot_in", 2)
        self._x = self.DeclareDiscreteState(BasicVector(np.zeros(4)))
        self._f = self.DeclareDiscreteState(BasicVector(np.zeros(1)))
        self.DeclarePeriodicDiscreteUpdateEvent(self.params.T, 0.0, self._update)
        state = {self.xd_ticket()}
        self.DeclareVectorOutputPort("alpha_est", 2, self._out(self._x, 0, 2),
                                     prerequisites_of_calc=state)
        self.DeclareVectorOutputPort(
            "alpha_foot", 2, lambda c, o: o.SetFromVector(self._foot_in.Eval(c)),
            prerequisites_of_calc={self._foot_in.ticket()})
        self.DeclareVectorOutputPort("gate", 1, self._out(self._x, 2, 3),
                                     prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("fault", 1, self._out(self._f, 0, 1),
                                     prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("fault_count", 1, self._out(self._x, 3, 4),
                                     prerequisites_of_calc=state)

    @staticmethod
    def _out(index, lo, hi):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(index).CopyToVector()[lo:hi])
        return calc

    def cop_error(self, p_cop) -> np.ndarray:
        """The saturated error ``e = [-(y_cop - y_ref), x_cop - x_ref]`` [m]."""
        x_ref, y_ref = self.params.cop_ref
        e = np.array([-(p_cop[1] - y_ref), p_cop[0] - x_ref], dtype=float)
        return np.clip(e, -self.params.error_limit, self.params.error_limit)

    def step(self, x: np.ndarray, p_cop) -> tuple[np.ndarray, bool]:
        """One update of the state ``x`` (4) with the measured COP; returns (state, fault)."""
        p = self.params
        x = np.array(x, dtype=float)
        p_cop = np.asarray(p_cop, dtype=float).reshape(2)
        if not np.all(np.isfinite(p_cop)):
            x[2] = 0.0
            x[3] += 1.0
            return x, True
        candidate = x[0:2] + np.array(p.K_i) * p.T * self.cop_error(p_cop)
        alpha = np.clip(candidate, -p.limit, p.limit)
        integrated = float(np.all(alpha == candidate))
        return np.array([alpha[0], alpha[1], integrated, x[3]]), False

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._x).CopyToVector()
        new, faulty = self.step(x, self._p_cop.Eval(context))
        discrete_state.get_mutable_vector(self._x).set_value(new)
        discrete_state.get_mutable_vector(self._f).set_value([float(faulty)])

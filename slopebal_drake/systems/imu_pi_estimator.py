"""Baseline ``imu_pi``: PI control of an ankle offset from the IMU (torso) inclination.

The paper's related work (its reference [8]) keeps a humanoid upright on a slope by feeding the
torso inclination measured by the IMU, heavily low-pass filtered, to a PI controller whose
output is an ankle offset: the body is leaned relative to the feet until the torso is upright.
The paper cites it as the IMU-based alternative to probing the terrain with the feet (the
filtering that the IMU's noise and the body's sway require makes it slow).

Here the offset is expressed as an inclination estimate ``alpha_est`` ``[x, y]`` so that the
block replaces :class:`~slopebal_drake.systems.logic_terrain_estimator.LogicTerrainEstimator`
in the controller: ``alpha_est`` goes through the same 8 Hz filter into the attitude
compensator (eqs. 22-25), which leans the COM reference by ``q0`` relative to the feet (the
ankle offset) and levels the upper body.  With the robot's body perpendicular to the board the
IMU reads the board's inclination; with the offset equal to the board's inclination the torso is
upright and the IMU reads zero, the PI's equilibrium.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from ._params import as_pair, check_positive, set_frozen

_OWNER = "ImuPiParams"


@dataclass(frozen=True)
class ImuPiParams:
    """Parameters of :class:`ImuPiEstimator`; two-axis values ``[x, y]``.

    Every value is checked on construction (``ValueError`` naming the field): ``K_p >= 0``,
    ``K_i >= 0``, ``0 < cutoff_hz < 1 / (2 T)``, ``0 < limit <= pi / 2``, ``T > 0``.
    The reference gives no numbers; the defaults are this project's choice: a 0.3 Hz
    measurement filter ("strong" filtering, well below the admittance's ~1.5 Hz sway), and a
    PI whose loop (plant gain about 1: the torso tilt falls one-for-one with the offset) crosses
    over near 0.12 Hz with about 80 deg of phase margin.
    """

    K_p: tuple[float, float] = (0.3, 0.3)  # proportional gain [-]
    K_i: tuple[float, float] = (0.8, 0.8)  # integral gain [1/s]
    cutoff_hz: float = 0.3  # first-order low-pass of the IMU inclination [Hz]
    limit: float = math.radians(30.0)  # |offset| bound, anti-windup [rad]
    T: float = 1e-3  # update period [s]; the controller period (the scenario sets it)

    def __post_init__(self):
        for name in ("K_p", "K_i"):
            pair = as_pair(_OWNER, name, getattr(self, name))
            for axis, v in zip("xy", pair, strict=True):
                if v < 0:
                    raise ValueError(f"{_OWNER}.{name}[{axis}] must be >= 0 (got {v})")
            set_frozen(self, name, pair)
        set_frozen(self, "T", check_positive(_OWNER, "T", self.T))
        fc = float(self.cutoff_hz)
        if not (math.isfinite(fc) and 0.0 < fc < 0.5 / self.T):
            raise ValueError(
                f"{_OWNER}.cutoff_hz must be in (0, {0.5 / self.T:g}) Hz (got {self.cutoff_hz!r})"
            )
        set_frozen(self, "cutoff_hz", fc)
        lim = check_positive(_OWNER, "limit", self.limit)
        if lim > math.pi / 2:
            raise ValueError(f"{_OWNER}.limit must be in (0, pi/2] rad (got {self.limit!r})")
        set_frozen(self, "limit", lim)

    @property
    def pole(self) -> float:
        """The measurement filter's discrete pole ``a = exp(-2 pi f_c T)``."""
        return math.exp(-2.0 * math.pi * self.cutoff_hz * self.T)


def torso_inclination(imu_wxyz) -> np.ndarray | None:
    """``[phi_x, phi_y]`` [rad] of the IMU's z axis in W, by the convention of eq. (19).

    ``phi_x = atan2(-z(y), z(z))``, ``phi_y = atan2(z(x), z(z))`` with ``z = R_W,IMU [0, 0, 1]``;
    None if the quaternion is not finite or has zero norm.
    """
    q = np.asarray(imu_wxyz, dtype=float).reshape(4)
    norm = float(np.linalg.norm(q))
    if not (np.all(np.isfinite(q)) and norm > 1e-6):
        return None
    z = RotationMatrix(Quaternion(q / norm)).matrix()[:, 2]
    return np.array([math.atan2(-z[1], z[2]), math.atan2(z[0], z[2])])


class ImuPiEstimator(LeafSystem):
    r"""PI ankle offset from the low-pass filtered IMU inclination (baseline ``imu_pi``).

    .. pydrake_system::

        name: ImuPiEstimator
        input_ports:
        - imu_orientation
        - alpha_foot_in
        output_ports:
        - alpha_est
        - alpha_foot
        - gate
        - fault
        - fault_count

    Input ports:

    - ``imu_orientation`` (4): quaternion ``[w, x, y, z]`` of the IMU (pelvis) in W [-]
      (normalised here).
    - ``alpha_foot_in`` (2): the feet's inclination, eq. (19) [rad], from a logic estimator; only
      copied to ``alpha_foot`` (monitoring), so that this block has the logic estimator's ports.

    Output ports (``alpha_est``, ``gate``, ``fault``, ``fault_count`` are the state: one period
    of delay; ``alpha_foot`` is direct feedthrough of ``alpha_foot_in``):

    - ``alpha_est`` (2): the ankle offset ``[x, y]``, used as the inclination estimate (B
      relative to W, eq. 19's convention) [rad].
    - ``alpha_foot`` (2): ``alpha_foot_in`` [rad].
    - ``gate`` (1): 1 if both axes' integrals integrated at the last step, 0 if anti-windup
      held one or the step was a fault [-].
    - ``fault`` (1): 1 if the last step's IMU quaternion was invalid (not finite, or norm
      below 1e-6), else 0; ``fault_count`` (1): the number of such steps [-].  (Only
      ``imu_orientation`` is checked, not ``alpha_foot_in``.)

    Equations, at step ``i`` (per axis, ``a = exp(-2 pi f_c T)``)::

        phi(i)     = torso inclination from the IMU, eq. (19)'s convention
        phi_f(i)   = a phi_f(i-1) + (1 - a) phi(i)                   strong low-pass
        I_c        = I(i-1) + K_i T phi_f(i)                          candidate integral
        I(i)       = I_c if |K_p phi_f(i) + I_c| <= limit or it moves |I| down, else I(i-1)
        alpha_est  = clip(K_p phi_f(i) + I(i), -limit, limit)

    Choices made (the reference gives the structure, not the numbers): the error is the torso's
    inclination itself (the set point is an upright torso); the filter is first order at
    ``cutoff_hz`` (ZOH equivalent); anti-windup is conditional integration (the integral is
    frozen while the output would saturate and integrating would push it further), and the
    output is clipped to ``limit``.  State (one group of 8): ``[phi_f (2), I (2),
    alpha_est (2), gate, fault_count]``, all zero initially; ``fault`` is recomputed each step
    and kept in a second group of 1.  A step with a non-finite or zero quaternion holds the
    state (the last estimate) and counts a fault.

    Args:
        params: :class:`ImuPiParams`.
    """

    def __init__(self, params: ImuPiParams | None = None):
        super().__init__()
        self.params = ImuPiParams() if params is None else params
        if not isinstance(self.params, ImuPiParams):
            raise TypeError("params must be an ImuPiParams")
        p = self.params
        self._imu = self.DeclareVectorInputPort("imu_orientation", 4)
        self._foot_in = self.DeclareVectorInputPort("alpha_foot_in", 2)
        self._x = self.DeclareDiscreteState(BasicVector(np.zeros(8)))
        self._f = self.DeclareDiscreteState(BasicVector(np.zeros(1)))
        self.DeclarePeriodicDiscreteUpdateEvent(p.T, 0.0, self._update)
        state = {self.xd_ticket()}
        self.DeclareVectorOutputPort("alpha_est", 2, self._out(self._x, 4, 6),
                                     prerequisites_of_calc=state)
        self.DeclareVectorOutputPort(
            "alpha_foot", 2, lambda c, o: o.SetFromVector(self._foot_in.Eval(c)),
            prerequisites_of_calc={self._foot_in.ticket()})
        self.DeclareVectorOutputPort("gate", 1, self._out(self._x, 6, 7),
                                     prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("fault", 1, self._out(self._f, 0, 1),
                                     prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("fault_count", 1, self._out(self._x, 7, 8),
                                     prerequisites_of_calc=state)

    @staticmethod
    def _out(index, lo, hi):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(index).CopyToVector()[lo:hi])
        return calc

    def step(self, x: np.ndarray, phi: np.ndarray | None) -> tuple[np.ndarray, bool]:
        """One update of the state ``x`` (8) with the measured inclination ``phi`` (or None).

        Returns the new state and whether the step was a fault.
        """
        p = self.params
        x = np.array(x, dtype=float)
        if phi is None:
            x[6] = 0.0
            x[7] += 1.0
            return x, True
        a = p.pole
        phi_f = a * x[0:2] + (1.0 - a) * phi
        integral = x[2:4].copy()
        k_p, k_i = np.array(p.K_p), np.array(p.K_i)
        candidate = integral + k_i * p.T * phi_f
        integrated = 1.0
        for k in range(2):
            u = k_p[k] * phi_f[k] + candidate[k]
            if abs(u) > p.limit and abs(candidate[k]) > abs(integral[k]):
                integrated = 0.0  # anti-windup: hold this axis' integral
            else:
                integral[k] = candidate[k]
        alpha = np.clip(k_p * phi_f + integral, -p.limit, p.limit)
        return np.concatenate([phi_f, integral, alpha, [integrated, x[7]]]), False

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._x).CopyToVector()
        new, faulty = self.step(x, torso_inclination(self._imu.Eval(context)))
        discrete_state.get_mutable_vector(self._x).set_value(new)
        discrete_state.get_mutable_vector(self._f).set_value([float(faulty)])

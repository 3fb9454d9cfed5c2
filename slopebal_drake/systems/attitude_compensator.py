"""Body attitude compensation, eqs. (22) to (25): the equilibrium from the inclination, and the
waist orientation in the base frame that keeps the waist upright in the world."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pydrake.math as dmath
from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.eigen_geometry import AngleAxis_
from pydrake.common.value import AbstractValue
from pydrake.math import RotationMatrix_
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from ._faults import all_finite, constants, floats_finite, frozen_tuple, scalar_value
from ._params import check_positive, set_frozen

_OWNER = "CompensatorParams"

#: ``paper``: eqs. (23)-(25) as printed; ``roll_pitch``: the exact inverse of a board whose
#: orientation is ``R_WB = Rx(roll) Ry(pitch)`` (see :class:`AttitudeCompensator`).
TILT_MODELS = ("paper", "roll_pitch")

# Below this |v| (eq. 25) the rotation is computed from its first-order expansion (identity at
# |v| = 0, the errata's rule, with the exact first derivatives for AutoDiffXd).
_SMALL_V = 1e-9


@dataclass(frozen=True)
class CompensatorParams:
    """Parameters of :class:`AttitudeCompensator`.

    ``tilt_model`` defaults to the paper's formula; ``T`` is this project's choice.  Checked on
    construction (``ValueError`` naming the field): ``tilt_model`` in :data:`TILT_MODELS`,
    ``T > 0``.  :func:`slopebal_drake.controller.build_controller` builds the compensator from
    ``ControllerParams.compensator``; a scenario sets only ``T`` (its ``controller.period_s``).
    """

    tilt_model: str = "paper"  # [-] "paper" (eqs. 23-25, default) | "roll_pitch"; TILT_MODELS
    # period of the fault monitor (last valid outputs, fault count) [s]; COMAN's 1 kHz loop
    # (not in the paper, paper_notes.md)
    T: float = 1e-3

    def __post_init__(self):
        if self.tilt_model not in TILT_MODELS:
            raise ValueError(
                f"{_OWNER}.tilt_model must be one of {', '.join(TILT_MODELS)} "
                f"(got {self.tilt_model!r})"
            )
        set_frozen(self, "T", check_positive(_OWNER, "T", self.T))


def _paper_wxyz_float(q0_x: float, q0_y: float) -> tuple[float, float, float, float]:
    """Eqs. (23)-(25) for floats: the quaternion ``[cos(phi/2), sin(phi/2) w_n]`` (w >= 0).

    The same rotation as the generic path's ``RotationMatrix(AngleAxis(phi, w_n))`` (to
    rounding): ``phi = atan2(|v|, r_z)`` is in ``[0, pi/2)`` since ``r_z > 0``, so ``w > 0``.
    """
    tan_x, tan_y = math.tan(q0_x), math.tan(q0_y)
    r_z = 1.0 / math.sqrt(1.0 + tan_x * tan_x + tan_y * tan_y)  # (23)
    r_x, r_y = r_z * tan_y, -r_z * tan_x
    norm_v2 = r_x * r_x + r_y * r_y
    if norm_v2 > _SMALL_V * _SMALL_V:
        norm_v = math.sqrt(norm_v2)
        half = 0.5 * math.atan2(norm_v, r_z)  # (25)
        s = math.sin(half) / norm_v
        return (math.cos(half), -r_y * s, r_x * s, 0.0)  # (24), w_n = Rz(90) v_n
    # First order: rotation vector phi w_n ~ [-r_y, r_x, 0] / r_z.
    h1, h2 = -0.5 * r_y / r_z, 0.5 * r_x / r_z
    n = math.sqrt(1.0 + h1 * h1 + h2 * h2)
    return (1.0 / n, h1 / n, h2 / n, 0.0)


def _canonical_wxyz(q):
    """Quaternion [w, x, y, z] with w >= 0 (q and -q are the same rotation)."""
    w = q[0].value() if isinstance(q[0], AutoDiffXd) else q[0]
    return -q if w < 0 else q


@TemplateSystem.define("AttitudeCompensator_", T_list=(float, AutoDiffXd))
def AttitudeCompensator_(T):
    """Scalar-type template of :class:`AttitudeCompensator` (float and AutoDiffXd)."""

    class Impl(LeafSystem_[T]):
        r"""Equilibrium ``q0`` (22) and waist orientation ``R_body`` in B (23)-(25).

        .. pydrake_system::

            name: AttitudeCompensator
            input_ports:
            - alpha_filter
            - alpha_filter_dot
            output_ports:
            - q0
            - q0_dot
            - R_body
            - fault
            - fault_count

        Input ports (from :class:`InclinationFilter`): ``alpha_filter`` (2) [rad] and
        ``alpha_filter_dot`` (2) [rad/s], ``[x, y]``, the inclination of B relative to W in
        eq. (19)'s convention.

        Output ports (stateless, direct feedthrough):

        - ``q0`` (2): equilibrium of the admittance, ``q0 = -alpha_filter`` (22) [rad].
        - ``q0_dot`` (2): ``-alpha_filter_dot``, the rate of (22) used in (12) [rad/s].
        - ``R_body`` (4): quaternion ``[w, x, y, z]`` (``w >= 0``) of the waist (pelvis) frame
          in B: the orientation that keeps the waist upright in W.
        - ``fault`` (1): 1 while an input is not finite, else 0 (direct feedthrough).
        - ``fault_count`` (1): number of monitor ticks (every ``params.T`` from t = 0) at which
          an input was not finite [-].

        Equations (tilt model ``paper``, the default)::

            q0 = -alpha^filter                                                          (22)
            r_z = cos(atan2(sqrt(tan^2 q0^x + tan^2 q0^y), 1)),
            r_x = r_z tan(q0^y),  r_y = r_z tan(-q0^x)                                  (23)
            phi = atan2(sqrt(r_x^2 + r_y^2), r_z),  v = [r_x, r_y, 0],  v_n = v / |v|,
            w_n = Rz(90 deg) v_n = [-v_n(y), v_n(x), 0]                                 (25)
            R_body = Rodrigues(w_n, phi) = AngleAxis(phi, w_n)                          (24)

        and ``R_body = I`` when ``|v| -> 0`` (errata: flat ground).  ``r_z`` is computed as
        ``1 / sqrt(1 + tan^2 q0^x + tan^2 q0^y)`` (the same number, differentiable at 0), and
        below ``|v| = 1e-9`` the rotation is the first-order expansion about the identity
        (exactly the identity at ``|v| = 0``, with the right derivatives for AutoDiffXd).

        Sign interpretation (checked, no sign change needed): ``r`` is W's vertical expressed in
        B when B is tilted by ``alpha`` (``alpha`` read as in eq. 19 from B's normal
        ``k_b``: ``k_b ~ [tan alpha_y, -tan alpha_x, 1]``, ``r ~ [-tan alpha_y, tan alpha_x,
        1]``), and ``R_body`` is the rotation about a horizontal axis of B taking B's z axis to
        ``r``.  So ``R_body`` is the waist orientation in B, ``R_W,waist = R_WB R_body`` has a
        vertical z axis; e.g. a board pitched front-down by ``beta`` (``alpha_y = beta``)
        gives ``R_body = Ry(-beta)``.

        What "upright" covers: ``alpha`` (2 numbers) carries no yaw, so (23)-(25) invert B's
        tilt exactly only when B is tilted about a horizontal axis (``R_WB`` a pure "swing"
        from W); then ``R_WB R_body = I``.  On this project's gimbal board,
        ``R_WB = Rx(roll) Ry(pitch)`` carries the extra rotation about the normal that
        composing two tilts produces, and the paper's formula leaves the waist tilted by a
        third-order error: 0 on either axis alone, 0.03 deg at 5 deg roll and 5 deg pitch,
        0.2 deg at 10/10 deg, 1.7 deg at 20/20 deg (and a rotation about the vertical of up to
        3.6 deg; see tests/test_attitude_compensator.py).  Tilt model ``roll_pitch``
        inverts (19) for that board, ``roll = alpha_x``,
        ``pitch = atan(tan(alpha_y) cos(alpha_x))``, and outputs
        ``R_body = (Rx(roll) Ry(pitch))^T``, so that ``R_WB R_body = I`` exactly there.

        Faults (issue 8): an output whose input is NaN or inf (``q0`` and ``R_body`` read
        ``alpha_filter``, ``q0_dot`` reads ``alpha_filter_dot``) holds its value of the last
        monitor tick at which that input was finite (``q0 = q0_dot = 0``, ``R_body = I`` before
        the first one), and ``fault`` is 1.  The memory and ``fault_count`` are an abstract state
        updated by a periodic unrestricted update every ``params.T``; the block has no
        discrete state and stays a pure feedthrough for finite inputs.

        Args:
            params: :class:`CompensatorParams` (default: the paper's formula).
        """

        def _construct(self, params: CompensatorParams | None = None, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self.params = CompensatorParams() if params is None else params
            if not isinstance(self.params, CompensatorParams):
                raise TypeError("params must be a CompensatorParams")
            self._alpha = self.DeclareVectorInputPort("alpha_filter", 2)
            self._alpha_dot = self.DeclareVectorInputPort("alpha_filter_dot", 2)
            # Fault memory: [q0 (2), q0_dot (2), R_body (4)] of the last valid ticks, count;
            # for floats a tuple, as the fresh values (no numpy call per tick, see _faults).
            memory0 = [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
            self._memory_index = self.DeclareAbstractState(AbstractValue.Make(
                frozen_tuple(memory0) if T is float else constants(T, memory0)
            ))
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                self.params.T, 0.0, self._update_memory
            )
            memory = self.abstract_state_ticket(self._memory_index)
            alpha, alpha_dot = self._alpha.ticket(), self._alpha_dot.ticket()
            # The outputs of the current inputs, computed once per input change:
            # (alpha finite, [q0 (2), R_body (4)]) and (alpha_dot finite, q0_dot (2)).
            self._fresh_alpha = self.DeclareCacheEntry(
                "q0 and R_body of the current alpha_filter",
                ValueProducer(allocate=lambda: AbstractValue.Make((False, None)),
                              calc=self._calc_fresh_alpha),
                {alpha},
            )
            self._fresh_alpha_dot = self.DeclareCacheEntry(
                "q0_dot of the current alpha_filter_dot",
                ValueProducer(allocate=lambda: AbstractValue.Make((False, None)),
                              calc=self._calc_fresh_alpha_dot),
                {alpha_dot},
            )
            self._q0 = self.DeclareVectorOutputPort(
                "q0", 2, self._calc_q0, prerequisites_of_calc={alpha, memory}
            )
            self._q0_dot = self.DeclareVectorOutputPort(
                "q0_dot", 2, self._calc_q0_dot, prerequisites_of_calc={alpha_dot, memory}
            )
            self._R_body = self.DeclareVectorOutputPort(
                "R_body", 4, self._calc_R_body, prerequisites_of_calc={alpha, memory}
            )
            self._fault = self.DeclareVectorOutputPort(
                "fault", 1, self._calc_fault, prerequisites_of_calc={alpha, alpha_dot}
            )
            self._fault_count = self.DeclareVectorOutputPort(
                "fault_count", 1, self._calc_fault_count, prerequisites_of_calc={memory}
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, converter=converter)

        def get_alpha_filter_input_port(self):
            return self._alpha

        def get_alpha_filter_dot_input_port(self):
            return self._alpha_dot

        def get_q0_output_port(self):
            return self._q0

        def get_q0_dot_output_port(self):
            return self._q0_dot

        def get_R_body_output_port(self):
            return self._R_body

        def get_fault_output_port(self):
            return self._fault

        def get_fault_count_output_port(self):
            return self._fault_count

        def _memory(self, context):
            return context.get_abstract_state(self._memory_index).get_value()

        def _finite(self, x) -> bool:
            return floats_finite(x) if T is float else all_finite(x)

        def _calc_fresh_alpha(self, context, value):
            alpha = self._alpha.Eval(context)
            if not self._finite(alpha):
                value.set_value((False, None))
                return
            if T is float:  # a tuple [q0 (2), R_body (4)]
                a_x, a_y = alpha.tolist()
                if self.params.tilt_model == "roll_pitch":
                    wxyz = _canonical_wxyz(self._roll_pitch_wxyz(alpha)).tolist()
                else:
                    wxyz = _paper_wxyz_float(-a_x, -a_y)
                value.set_value((True, (-a_x, -a_y, *wxyz)))  # (22), (23)-(25)
                return
            if self.params.tilt_model == "roll_pitch":
                wxyz = _canonical_wxyz(self._roll_pitch_wxyz(alpha))
            else:
                wxyz = _canonical_wxyz(self._paper_wxyz(-alpha))
            value.set_value((True, np.concatenate([-alpha, wxyz])))  # (22), (23)-(25)

        def _calc_fresh_alpha_dot(self, context, value):
            alpha_dot = self._alpha_dot.Eval(context)
            if not self._finite(alpha_dot):
                value.set_value((False, None))
                return
            if T is float:
                a_x, a_y = alpha_dot.tolist()
                value.set_value((True, (-a_x, -a_y)))
                return
            value.set_value((True, -alpha_dot))

        def _q0_value(self, context):
            finite, out = self._fresh_alpha.Eval(context)
            return out[0:2] if finite else self._memory(context)[0:2]

        def _q0_dot_value(self, context):
            finite, out = self._fresh_alpha_dot.Eval(context)
            return out if finite else self._memory(context)[2:4]

        def _R_body_value(self, context):
            finite, out = self._fresh_alpha.Eval(context)
            return out[2:6] if finite else self._memory(context)[4:8]

        def _faulty(self, context) -> bool:
            return not (self._fresh_alpha.Eval(context)[0]
                        and self._fresh_alpha_dot.Eval(context)[0])

        def _update_memory(self, context, state):
            memory = self._memory(context)
            if T is float:  # each cache entry read once; tuples throughout
                alpha_ok, alpha_out = self._fresh_alpha.Eval(context)
                rate_ok, rate_out = self._fresh_alpha_dot.Eval(context)
                new = (*(alpha_out[0:2] if alpha_ok else memory[0:2]),
                       *(rate_out if rate_ok else memory[2:4]),
                       *(alpha_out[2:6] if alpha_ok else memory[4:8]),
                       memory[8] + (0.0 if alpha_ok and rate_ok else 1.0))
                state.get_mutable_abstract_state(self._memory_index).set_value(
                    frozen_tuple(new))
                return
            count = scalar_value(memory[8]) + (1.0 if self._faulty(context) else 0.0)
            new = np.concatenate([
                self._q0_value(context), self._q0_dot_value(context),
                self._R_body_value(context), constants(T, [count]),
            ])
            state.get_mutable_abstract_state(self._memory_index).set_value(new)

        def _calc_q0(self, context, output):
            output.SetFromVector(self._q0_value(context))

        def _calc_q0_dot(self, context, output):
            output.SetFromVector(self._q0_dot_value(context))

        def _calc_R_body(self, context, output):
            output.SetFromVector(self._R_body_value(context))

        def _calc_fault(self, context, output):
            output.SetFromVector(constants(T, [1.0 if self._faulty(context) else 0.0]))

        def _calc_fault_count(self, context, output):
            output.SetFromVector(self._memory(context)[8:9])

        @staticmethod
        def _paper_wxyz(q0):
            tan_x, tan_y = np.tan(q0[0]), np.tan(q0[1])
            r_z = 1.0 / np.sqrt(1.0 + tan_x * tan_x + tan_y * tan_y)  # (23)
            r_x, r_y = r_z * tan_y, r_z * (-tan_x)
            norm_v2 = r_x * r_x + r_y * r_y
            norm_v2_value = norm_v2.value() if T is not float else norm_v2
            if norm_v2_value > _SMALL_V * _SMALL_V:
                norm_v = np.sqrt(norm_v2)
                phi = dmath.atan2(norm_v, r_z)  # (25)
                w_n = np.array([-r_y / norm_v, r_x / norm_v, 0.0 * r_x])  # Rz(90 deg) v_n
                R = RotationMatrix_[T](AngleAxis_[T](phi, w_n))  # (24)
                return R.ToQuaternion().wxyz()
            # First order: rotation vector phi w_n ~ [-r_y, r_x, 0] / r_z.
            half = np.array([1.0 + 0.0 * r_z, -0.5 * r_y / r_z, 0.5 * r_x / r_z, 0.0 * r_z])
            return half / np.sqrt(sum(h * h for h in half))

        @staticmethod
        def _roll_pitch_wxyz(alpha):
            roll = alpha[0]
            pitch = dmath.atan2(np.tan(alpha[1]) * np.cos(alpha[0]), 1.0)
            R_WB = RotationMatrix_[T].MakeXRotation(roll) @ RotationMatrix_[T].MakeYRotation(
                pitch
            )
            return R_WB.inverse().ToQuaternion().wxyz()

    return Impl


#: The float instantiation; ``AttitudeCompensator(params)``.
AttitudeCompensator = AttitudeCompensator_[None]

"""Resultant torque, normal force and COP of the two foot wrenches in the base frame, eq. (16)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pydrake.math as dmath
from pydrake.common.value import AbstractValue
from pydrake.math import RollPitchYaw
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from ._faults import all_finite, constants, floats_finite, frozen_tuple, scalar_value
from ._params import as_vector, check_positive, set_frozen

_OWNER = "FootForceTorqueParams"


@dataclass(frozen=True)
class FootForceTorqueParams:
    """Poses of the two F/T sensor frames S in the base frame B, and the COP force threshold.

    Defaults follow ``docs/design.md``: with the feet flat at the nominal stance the sensors are
    at ``p_BSl = (0, +0.0726, 0.025)``, ``p_BSr = (0, -0.0726, 0.025)`` m with ``R_BS = I``
    (ankles 0.1452 m apart, ``coman_datasheet.md``; the paper gives no sensor poses).
    ``f_z_min`` and ``T`` are this project's choices (the paper gives neither).  Every field is
    checked on construction (``ValueError`` naming the field): poses 3 finite numbers,
    ``f_z_min > 0``, ``T > 0``.
    """

    # left sensor origin in B [m], design.md (data sheet stance)
    p_BSl: tuple[float, float, float] = (0.0, 0.0726, 0.025)
    # right sensor origin in B [m], design.md (data sheet stance)
    p_BSr: tuple[float, float, float] = (0.0, -0.0726, 0.025)
    rpy_BSl: tuple[float, float, float] = (0.0, 0.0, 0.0)  # R_BSl roll-pitch-yaw [rad], design.md
    rpy_BSr: tuple[float, float, float] = (0.0, 0.0, 0.0)  # R_BSr roll-pitch-yaw [rad], design.md
    f_z_min: float = 1.0  # COP denominator floor, p_cop uses max(f_z, f_z_min) [N]; project choice
    # period of the fault monitor (last valid outputs, fault count) [s]; COMAN's 1 kHz loop
    # (paper_notes.md: T is not in the paper)
    T: float = 1e-3

    def __post_init__(self):
        for name in ("p_BSl", "p_BSr", "rpy_BSl", "rpy_BSr"):
            set_frozen(self, name, as_vector(_OWNER, name, getattr(self, name), 3))
        set_frozen(self, "f_z_min", check_positive(_OWNER, "f_z_min", self.f_z_min))
        set_frozen(self, "T", check_positive(_OWNER, "T", self.T))


def _wrench_map(R_BS, p_BS) -> np.ndarray:
    """6x6 map of a sensor wrench ``[tau_S; f_S]`` to ``[tau about B's origin; f]`` in B."""
    p = np.asarray(p_BS, dtype=float)
    p_cross = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
    M = np.zeros((6, 6))
    M[0:3, 0:3] = R_BS
    M[0:3, 3:6] = p_cross @ R_BS
    M[3:6, 3:6] = R_BS
    return M


@TemplateSystem.define("FootForceTorqueResultant_")
def FootForceTorqueResultant_(T):
    """Scalar-type template of :class:`FootForceTorqueResultant`."""

    class Impl(LeafSystem_[T]):
        r"""Resultant of the two foot wrenches about B's origin, eq. (16), and the COP in B.

        .. pydrake_system::

            name: FootForceTorqueResultant
            input_ports:
            - wrench_left
            - wrench_right
            output_ports:
            - tau
            - f_z
            - p_cop
            - fault
            - fault_count

        Input ports (each 6 = ``[torque (3) [N m]; force (3) [N]]``, at the sensor origin,
        expressed in the sensor frame S; the wrench the foot, below the sensor, exerts on the
        leg above it, so ``f_z > 0`` when standing):

        - ``wrench_left`` (6), ``wrench_right`` (6).

        Output ports (stateless, direct feedthrough):

        - ``tau`` (2): ``[tau_x, tau_y]`` about B's origin, expressed in B [N m].
        - ``f_z`` (1): total force along B's z axis [N].
        - ``p_cop`` (2): ``[x_cop, y_cop]`` in B [m].
        - ``fault`` (1): 1 while an input is not finite (the outputs above are then held), else
          0 (direct feedthrough).
        - ``fault_count`` (1): number of monitor ticks (every ``params.T`` from t = 0) at which
          an input was not finite [-].

        Equations, with ``R_BS``, ``p_BS`` the sensor poses in B::

            f_B     = R_BSl f_l + R_BSr f_r
            tau_B   = R_BSl tau_l + R_BSr tau_r + p_BSl x (R_BSl f_l) + p_BSr x (R_BSr f_r)  (16)
            tau     = tau_B[x, y],   f_z = f_B[z]
            x_cop = -tau_y / max(f_z, f_z_min),   y_cop = tau_x / max(f_z, f_z_min)

        A COP ahead of B's origin gives ``tau_y < 0``; to the left, ``tau_x > 0``.  Because B's
        origin is on the sole plane, the COP formula is exact for contact forces acting on that
        plane, whatever their horizontal components (the foot below the sensor is massless in
        this computation).

        Decision (low load): the COP's denominator is floored at ``params.f_z_min`` (1 N by
        default), so as the normal force vanishes (a foot lifted, the robot in the air, or a
        pulling force) the COP stays finite and continuous in the inputs: it equals the moment
        divided by ``f_z_min`` and shrinks toward B's origin as the moments vanish.  Consumers
        that must know about lost contact should read ``f_z``.

        Faults (issue 8): if any component of either wrench is NaN or inf, ``tau``, ``f_z`` and
        ``p_cop`` hold the values of the last monitor tick whose inputs were finite (zeros
        before the first one) and ``fault`` is 1.  That memory and ``fault_count`` are the
        block's only state, an abstract state updated by a periodic unrestricted update every
        ``params.T``: the block has no discrete state and stays a pure feedthrough for finite
        inputs (the equations above, unchanged).  A wrench that reads zero (a dropout) is
        finite: it is not a fault here, and shows as ``f_z`` near 0.

        Args:
            params: :class:`FootForceTorqueParams` (defaults: design.md sensor poses).
        """

        def _construct(self, params: FootForceTorqueParams | None = None, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self.params = FootForceTorqueParams() if params is None else params
            if not isinstance(self.params, FootForceTorqueParams):
                raise TypeError("params must be a FootForceTorqueParams")
            p = self.params
            self._R_BSl = RollPitchYaw(p.rpy_BSl).ToRotationMatrix().matrix()
            self._R_BSr = RollPitchYaw(p.rpy_BSr).ToRotationMatrix().matrix()
            self._p_BSl = np.array(p.p_BSl)
            self._p_BSr = np.array(p.p_BSr)
            # [tau_B; f_B] = M_l w_l + M_r w_r, M_s = [[R_BS, [p_BS]x R_BS], [0, R_BS]] (16).
            self._M = [_wrench_map(R, p_BS) for R, p_BS in
                       ((self._R_BSl, self._p_BSl), (self._R_BSr, self._p_BSr))]
            # Float path: the rows tau_x, tau_y, f_z of [M_l, M_r] as (index, coefficient)
            # pairs of their non-zero entries in [w_l; w_r] (12).
            M_lr = np.hstack(self._M)
            self._terms = [[(j, float(M_lr[i, j])) for j in range(12) if M_lr[i, j] != 0.0]
                           for i in (0, 1, 5)]
            self._wl = self.DeclareVectorInputPort("wrench_left", 6)
            self._wr = self.DeclareVectorInputPort("wrench_right", 6)
            # The outputs of the current inputs, computed once per input change:
            # (inputs finite, [tau (2), f_z (1), p_cop (2)]).
            self._fresh = self.DeclareCacheEntry(
                "resultant of the current inputs",
                ValueProducer(allocate=lambda: AbstractValue.Make((False, None)),
                              calc=self._calc_fresh),
                {self.all_input_ports_ticket()},
            )
            # Fault memory: [tau (2), f_z (1), p_cop (2)] of the last valid tick, fault count;
            # for floats a tuple (as the fresh outputs: no numpy call per tick, see _faults).
            self._memory_index = self.DeclareAbstractState(AbstractValue.Make(
                frozen_tuple([0.0] * 6) if T is float else constants(T, np.zeros(6))
            ))
            self.DeclarePeriodicUnrestrictedUpdateEvent(p.T, 0.0, self._update_memory)
            memory = self.abstract_state_ticket(self._memory_index)
            inputs = {self.all_input_ports_ticket()}
            held = {self.all_input_ports_ticket(), memory}  # feedthrough; memory on a fault
            self._tau = self.DeclareVectorOutputPort(
                "tau", 2, self._calc_tau, prerequisites_of_calc=held
            )
            self._f_z = self.DeclareVectorOutputPort(
                "f_z", 1, self._calc_f_z, prerequisites_of_calc=held
            )
            self._p_cop = self.DeclareVectorOutputPort(
                "p_cop", 2, self._calc_p_cop, prerequisites_of_calc=held
            )
            self._fault = self.DeclareVectorOutputPort(
                "fault", 1, self._calc_fault, prerequisites_of_calc=inputs
            )
            self._fault_count = self.DeclareVectorOutputPort(
                "fault_count", 1, self._calc_fault_count, prerequisites_of_calc={memory}
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, converter=converter)

        def get_wrench_left_input_port(self):
            return self._wl

        def get_wrench_right_input_port(self):
            return self._wr

        def get_tau_output_port(self):
            return self._tau

        def get_f_z_output_port(self):
            return self._f_z

        def get_p_cop_output_port(self):
            return self._p_cop

        def get_fault_output_port(self):
            return self._fault

        def get_fault_count_output_port(self):
            return self._fault_count

        def _resultant(self, context):
            """(tau_B about B's origin (3), f_B (3)), both expressed in B."""
            out = self._M[0] @ self._wl.Eval(context) + self._M[1] @ self._wr.Eval(context)
            return out[0:3], out[3:6]

        def _finite(self, w_l, w_r) -> bool:
            return floats_finite(w_l, w_r) if T is float else all_finite(w_l, w_r)

        def _calc_fresh(self, context, value):
            w_l, w_r = self._wl.Eval(context), self._wr.Eval(context)
            if not self._finite(w_l, w_r):
                value.set_value((False, None))
                return
            if T is float:  # the same sums (16) with Python floats, non-zero terms only
                w = w_l.tolist() + w_r.tolist()
                tau_x, tau_y, f_B_z = (sum(c * w[j] for j, c in terms) for terms in self._terms)
                f_z = max(f_B_z, self.params.f_z_min)
                value.set_value((True, (tau_x, tau_y, f_B_z, -tau_y / f_z, tau_x / f_z)))
                return
            out = self._M[0] @ w_l + self._M[1] @ w_r  # [tau_B; f_B], (16); scalar type T
            f_z = dmath.max(out[5], self.params.f_z_min)
            value.set_value(
                (True, np.array([out[0], out[1], out[5], -out[1] / f_z, out[0] / f_z]))
            )

        def _inputs_finite(self, context) -> bool:
            return self._fresh.Eval(context)[0]

        def _outputs(self, context):
            """``[tau (2), f_z (1), p_cop (2)]`` from the inputs, or held on a fault."""
            finite, out = self._fresh.Eval(context)
            if not finite:
                return context.get_abstract_state(self._memory_index).get_value()[0:5]
            return out

        def _update_memory(self, context, state):
            memory = context.get_abstract_state(self._memory_index).get_value()
            finite, out = self._fresh.Eval(context)
            if T is float:  # tuples
                new = (*out, memory[5]) if finite else (*memory[0:5], memory[5] + 1.0)
                state.get_mutable_abstract_state(self._memory_index).set_value(frozen_tuple(new))
                return
            if finite:
                new = np.concatenate([out, memory[5:6]])
            else:
                count = scalar_value(memory[5]) + 1.0
                new = np.concatenate([memory[0:5], constants(T, [count])])
            state.get_mutable_abstract_state(self._memory_index).set_value(new)

        def _calc_tau(self, context, output):
            output.SetFromVector(self._outputs(context)[0:2])

        def _calc_f_z(self, context, output):
            output.SetFromVector(self._outputs(context)[2:3])

        def _calc_p_cop(self, context, output):
            output.SetFromVector(self._outputs(context)[3:5])

        def _calc_fault(self, context, output):
            output.SetFromVector(constants(T, [0.0 if self._inputs_finite(context) else 1.0]))

        def _calc_fault_count(self, context, output):
            memory = context.get_abstract_state(self._memory_index).get_value()
            output.SetFromVector(memory[5:6])

    return Impl


#: The float instantiation; ``FootForceTorqueResultant(params)``.
FootForceTorqueResultant = FootForceTorqueResultant_[None]

"""Spring-sag compensation: the motor targets offset by the springs' low-passed deflection.

Not a block of the paper.  The paper's controller (and this project's default) commands each
series-elastic joint's motor to the IK's link-side angle, so under gravity the link sags by the
spring's deflection ``tau / K`` and the robot stands about 0.9 cm further back than its (rigid)
model thinks (``docs/experiment_I.md``).  COMAN measures that deflection (each joint has a motor-
and a link-side position sensor and a torque sensor, ``coman_datasheet.md``), and this block
feeds it forward, low-passed so that it corrects the static sag and leaves the fast compliance
the springs are there for.  It is an opt-in what-if (``controller.sag_compensation`` in a
scenario), off in every shipped experiment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from slopebal_drake.robot import model as m

from ._params import as_finite, check_positive, set_frozen

_OWNER = "SagCompensatorParams"


@dataclass(frozen=True)
class SagCompensatorParams:
    """Parameters of :class:`SpringSagCompensator` (all this project's choices).

    Attributes:
        time_constant_s: time constant ``tau_c`` of the deflection's first-order low-pass [s],
            > 0; long beside the springs' sway (a push's 4 rad/s, 0.25 s) so that it
            corrects the static sag and not the response to a push.
        gain: fraction ``g`` of the filtered deflection taken off the motor targets, in
            [0, 1] (1: the static link-side angle is the IK's).
        T: controller period [s], > 0.
    """

    time_constant_s: float = 1.0
    gain: float = 1.0
    T: float = 1e-3

    def __post_init__(self):
        set_frozen(self, "T", check_positive(_OWNER, "T", self.T))
        set_frozen(self, "time_constant_s",
                   check_positive(_OWNER, "time_constant_s", self.time_constant_s))
        g = as_finite(_OWNER, "gain", self.gain)
        if not 0.0 <= g <= 1.0:
            raise ValueError(f"{_OWNER}.gain must be in [0, 1] (got {self.gain!r})")
        set_frozen(self, "gain", g)

    @property
    def pole(self) -> float:
        """The discrete low-pass pole ``a = tau_c / (tau_c + T)`` (backward Euler)."""
        return self.time_constant_s / (self.time_constant_s + self.T)


class SpringSagCompensator(LeafSystem):
    r"""Motor-side targets that put the series-elastic joints' static link angle where the IK
    asks.

    .. pydrake_system::

        name: SpringSagCompensator
        input_ports:
        - desired_state_link
        - deflection
        output_ports:
        - desired_state
        - deflection_filtered
        - fault_count

    Input ports:

    - ``desired_state_link`` (2n): ``[q_d; v_d]`` [rad, rad/s] in the plant's actuator order
      (``actuated_joint_names``), the IK's output: link-side angles, which the default
      controller sends to the motors unchanged.
    - ``deflection`` (23): the springs' measured deflection ``delta = q_link - q_motor`` [rad]
      (the encoders' two position sensors), ``JOINT_NAMES`` order; 0 at a rigid joint.

    Output ports:

    - ``desired_state`` (2n): ``[q_d - g delta_f; v_d]`` [rad, rad/s], actuator order (only
      the series-elastic joints' targets move: ``delta_f`` is 0 elsewhere).  Direct
      feedthrough from ``desired_state_link``: the block adds no delay to the IK's command.
    - ``deflection_filtered`` (23): ``delta_f`` [rad], ``JOINT_NAMES`` order.
    - ``fault_count`` (1): ticks at which ``deflection`` was not finite [-].

    Equations (one state ``delta_f`` (23), updated every ``T`` from t = 0, backward Euler of
    ``tau_c d(delta_f)/dt = delta - delta_f``)::

        delta_f[k+1] = a delta_f[k] + (1 - a) delta[k],   a = tau_c / (tau_c + T)
        q_motor_d    = q_d - g delta_f

    With the motor tracking ``q_motor_d`` and the link at ``q_motor + delta``, the link settles
    at ``q_d + (1 - g) delta``: ``g = 1`` takes the static sag out.  ``delta_f`` starts at 0,
    so the compensation comes in over ``tau_c`` (no step at the start).  A non-finite
    ``deflection`` leaves ``delta_f`` as it was (counted in ``fault_count``).

    Args:
        actuated_joint_names: link-side joint names in the plant's actuator order.
        params: :class:`SagCompensatorParams`.
    """

    def __init__(self, actuated_joint_names, params: SagCompensatorParams = SagCompensatorParams()):
        super().__init__()
        self.params = params
        names = list(actuated_joint_names)
        unknown = [n for n in names if n not in m.JOINT_NAMES]
        if unknown:
            raise ValueError(f"SpringSagCompensator: unknown joint names {unknown}")
        self._n = len(names)
        # deflection (JOINT_NAMES order) -> actuator order
        self._perm = np.array([m.JOINT_NAMES.index(n) for n in names])
        self._u = self.DeclareVectorInputPort("desired_state_link", 2 * self._n)
        self._delta = self.DeclareVectorInputPort("deflection", m.NUM_JOINTS)
        self._state = self.DeclareDiscreteState(BasicVector(np.zeros(m.NUM_JOINTS)))
        self._faults = self.DeclareDiscreteState(BasicVector(np.zeros(1)))
        self.DeclarePeriodicDiscreteUpdateEvent(params.T, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "desired_state", 2 * self._n, self._calc,
            prerequisites_of_calc={self._u.ticket(), self.xd_ticket()})
        self.DeclareStateOutputPort("deflection_filtered", self._state)
        self.DeclareStateOutputPort("fault_count", self._faults)

    def _update(self, context, discrete_state):
        delta = self._delta.Eval(context)
        if not np.isfinite(delta).all():
            count = context.get_discrete_state(self._faults).GetAtIndex(0)
            discrete_state.get_mutable_vector(self._faults).SetAtIndex(0, count + 1.0)
            return
        a = self.params.pole
        x = context.get_discrete_state(self._state).CopyToVector()
        discrete_state.get_mutable_vector(self._state).set_value(a * x + (1.0 - a) * delta)

    def _calc(self, context, output):
        u = np.array(self._u.Eval(context), copy=True)
        delta_f = context.get_discrete_state(self._state).CopyToVector()
        u[: self._n] -= self.params.gain * delta_f[self._perm]
        output.SetFromVector(u)

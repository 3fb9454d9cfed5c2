"""The paper's passivity-based admittance controller, eqs. (11) to (15), as a Drake system.

Per axis (lateral about x, sagittal about y) the 1-DOF admittance law turns the measured torque
``tau`` about the base frame B into the angular COM reference ``theta_d`` that makes the robot
behave, at the COM, like the desired spring-damper ``K_d``, ``B_d`` about the equilibrium
``q0``; eq. (15) turns the two angles into the COM position reference in B.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from ._faults import all_finite, constants, scalar_value
from ._params import as_pair, check_positive, set_frozen

# COM-level stiffness K_s = [x (lateral), y (sagittal)] [N m/rad] per robot variant.
# Identified on the simulated robot by slopebal_drake.identification.identify_K_s (pelvis pushed
# at COM height with the joint references fixed, fit of tau_ext + m g l sin q = K_s (theta_d - q));
# tests/test_identification.py re-identifies them within 10 %. This dict is the only place the
# defaults live. Gravity-like loading (COM leans commanded through the IK) gives a softer
# sagittal value, about 390 N m/rad, for the series-elastic robot: see docs/model.md.
K_S_IDENTIFIED: dict[str, tuple[float, float]] = {
    "series_elastic": (17810.0, 668.3),
    "rigid": (34800.0, 6282.0),
}

# COM-level pendulum of the whole robot about B's origin, from the rigid model
# (slopebal_drake.robot.model.make_controller_plant) at the nominal stance: total mass
# 31.46 kg, COM 0.529 m above the soles and 0.040 m ahead of B's origin (|p_BCom| = 0.530 m).
# The data sheet (Sec. 9) gives about 31.5 kg and 0.535 m.
ROBOT_MASS_DEFAULT = 31.46  # [kg]
COM_HEIGHT_DEFAULT = 0.53  # [m]

_OWNER = "AdmittanceParams"


@dataclass(frozen=True)
class AdmittanceParams:
    """Parameters of :class:`DiscreteAdmittance`; two-axis fields are ``(x, y)``.

    Defaults are the paper's (Section III) where it gives them (``K_d``, ``B_d``); ``K_s`` is
    identified on the simulated robot (:data:`K_S_IDENTIFIED`), ``m`` and ``l`` come from the
    rigid model (``ROBOT_MASS_DEFAULT``, ``COM_HEIGHT_DEFAULT``), the rest are this project's
    choices; :func:`slopebal_drake.diagram.controller_params_from_scenario` sets every field
    but ``g`` and ``fault_monitor`` for a run: ``K_d``, ``B_d``, ``compliant`` and ``K_s`` (if
    given) from the scenario's ``controller``, ``m`` (the simulated robot's mass), ``l``,
    ``theta_d_init`` and ``tau_init`` (from the COM the controller's rigid model gives for the
    commanded initial posture), ``T`` from ``controller.period_s``.  Every field is checked on
    construction: ``K_d``, ``B_d``, ``K_s``, ``m``, ``l``, ``T``, ``g`` must be finite and > 0
    and ``K_d < K_s`` per axis (the paper's design condition), else ``ValueError`` naming the
    field.  Load from YAML with ``load_params(AdmittanceParams, filename=...)``.
    """

    K_d: tuple[float, float] = (225.0, 110.0)  # desired stiffness [N m/rad], Sec. III
    B_d: tuple[float, float] = (135.0, 50.0)  # desired damping [N m s/rad], Sec. III
    # COM stiffness [N m/rad], eqs. (12), (14); identified (K_S_IDENTIFIED, series-elastic)
    K_s: tuple[float, float] = K_S_IDENTIFIED["series_elastic"]
    m: float = ROBOT_MASS_DEFAULT  # pendulum mass, eq. (14) [kg]; rigid model, see above
    # pendulum length, COM to B's origin, eqs. (14), (15) [m]; rigid model, see above
    l: float = COM_HEIGHT_DEFAULT
    # control period, eqs. (10), (11) [s]; COMAN's 1 kHz loop (not in the paper, paper_notes.md)
    T: float = 1e-3
    g: float = 9.81  # gravity [m/s^2], standard value (Drake's default is the same)
    # True: A from (12) (elastic robot, COMAN); False: (13) (stiff robot) [-]
    compliant: bool = True
    theta_d_init: tuple[float, float] = (0.0, 0.0)  # initial theta_d(i-1) [rad]; upright
    tau_init: tuple[float, float] = (0.0, 0.0)  # initial tau(i-1) [N m]; unloaded
    # Add the fault monitor (a second discrete state group and the ports fault, fault_count);
    # off by default (one state group, for Linearize); the closed loop turns it on.
    fault_monitor: bool = False

    def __post_init__(self):
        for name in ("K_d", "B_d", "K_s", "theta_d_init", "tau_init"):
            set_frozen(self, name, as_pair(_OWNER, name, getattr(self, name)))
        for name in ("K_d", "B_d", "K_s"):
            for axis, v in zip("xy", getattr(self, name), strict=True):
                check_positive(_OWNER, f"{name}[{axis}]", v)
        for axis, kd, ks in zip("xy", self.K_d, self.K_s, strict=True):
            if not kd < ks:
                raise ValueError(
                    f"{_OWNER}.K_d[{axis}] = {kd:g} N m/rad must be < K_s[{axis}] = {ks:g} "
                    f"N m/rad (allowed: 0 < K_d < K_s, the paper's design condition)"
                )
        for name in ("m", "l", "T", "g"):
            set_frozen(self, name, check_positive(_OWNER, name, getattr(self, name)))
        for name in ("compliant", "fault_monitor"):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ValueError(f"{_OWNER}.{name} must be true or false (got {value!r})")

    @classmethod
    def for_variant(cls, variant: str, **overrides) -> AdmittanceParams:
        """The defaults with ``K_s`` of a robot variant (``"series_elastic"`` or ``"rigid"``)."""
        if variant not in K_S_IDENTIFIED:
            raise ValueError(
                f"robot variant must be one of {', '.join(K_S_IDENTIFIED)} (got {variant!r})"
            )
        return cls(**{"K_s": K_S_IDENTIFIED[variant], **overrides})


@TemplateSystem.define("DiscreteAdmittance_")
def DiscreteAdmittance_(T):
    """Scalar-type template of :class:`DiscreteAdmittance` (float, AutoDiffXd, Expression)."""

    class Impl(LeafSystem_[T]):
        r"""Discrete admittance control, eqs. (11) to (15), per axis ``[x, y]``.

        .. pydrake_system::

            name: DiscreteAdmittance
            input_ports:
            - tau
            - q0
            - q0_dot
            - alpha
            output_ports:
            - theta_d
            - p_BCom_d
            - fault (with params.fault_monitor)
            - fault_count (with params.fault_monitor)

        Input ports (two-axis vectors are ``[x (lateral, about B_x), y (sagittal, about B_y)]``):

        - ``tau`` (2): resultant torque about B's origin of the wrenches the feet apply to the
          robot, eq. (16) [N m] (from :class:`FootForceTorqueResultant`).
        - ``q0`` (2): equilibrium of the desired spring-damper, eq. (22) [rad].
        - ``q0_dot`` (2): its rate [rad/s].
        - ``alpha`` (2): terrain inclination used in the gravity torque (14) [rad].

        Output ports (the discrete state: no direct feedthrough, one period of delay):

        - ``theta_d`` (2): COM angular reference in B [rad]; ``theta_d^y > 0`` leans the COM
          forward (+x), ``theta_d^x > 0`` toward -y (right-handed about B's axes).
        - ``p_BCom_d`` (3): COM position reference ``[x_d, y_d, z_d]`` in B, eq. (15) [m].
        - ``fault`` (1), only with ``params.fault_monitor``: 1 if the last step's inputs were
          not all finite, else 0.
        - ``fault_count`` (1), only with ``params.fault_monitor``: number of such steps [-].

        Equations, at step ``i`` with period ``T``, per axis::

            tau_dot(i) = (tau(i) - tau(i-1)) / T                          (backward difference)
            tau_g(i)   = m g l sin(theta_d(i-1) - tau(i)/K_s + alpha(i))   (14), K_c -> K_s
            A(i) = K_d q0 + B_d q0_dot + (K_d - K_s)/K_s tau + B_d/K_s tau_dot - tau_g   (12)
            A(i) = K_d q0 + B_d q0_dot - tau - tau_g          (13), if params.compliant is False
            theta_d(i) = T/(K_d T + B_d) A(i) + B_d/(K_d T + B_d) theta_d(i-1)           (11)

        and from the two angles (15)::

            z_d = l cos(atan2(sqrt(tan^2 theta_d^x + tan^2 theta_d^y), 1))
                = l / sqrt(1 + tan^2 theta_d^x + tan^2 theta_d^y)
            x_d = z_d tan(theta_d^y),   y_d = z_d tan(-theta_d^x)

        The second form of ``z_d`` is the same number and is the one computed: it has no square
        root of zero, so its derivatives (``ToAutoDiffXd``) exist at the upright pose.

        Decisions the paper leaves open:

        - State (one discrete group of 4): ``[theta_d(i-1) (2), tau(i-1) (2)]``, updated by a
          periodic discrete update every ``T`` starting at t = 0.  Initial values are
          ``params.theta_d_init`` and ``params.tau_init`` (both zero by default), or set per
          context with :meth:`set_initial_state`.  Starting with ``tau(i-1)`` far from the
          first measured ``tau`` gives a one-period spike of ``tau_dot``; set ``tau_init`` to
          the expected initial torque to avoid it.
        - The stiff formula (13) goes with (14) in the same limit ``K_s -> inf``, i.e.
          ``tau_g = m g l sin(theta_d(i-1) + alpha(i))``; ``K_s`` is then unused (but still
          validated).
        - ``m`` and ``l`` describe the whole robot as one pendulum about B's origin (the sole
          plane), ``l`` being the COM height above the soles at the upright pose.
        - Faults (issue 8): a step with a NaN or inf on any input leaves the state unchanged
          (``theta_d`` and ``p_BCom_d`` hold their last valid values, and ``tau(i-1)`` stays the
          last valid torque, so the first step after the fault differentiates across it).  With
          ``params.fault_monitor`` a second discrete state group ``[fault, fault_count]``
          records it; off by default, so that the block alone is a difference-equation system
          (one state group of 4) for Drake's ``Linearize`` and the reduced model.  Symbolic
          inputs count as finite.

        Args:
            params: :class:`AdmittanceParams` (defaults: the paper's gains).
        """

        def _construct(self, params: AdmittanceParams | None = None, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self.params = AdmittanceParams() if params is None else params
            if not isinstance(self.params, AdmittanceParams):
                raise TypeError("params must be an AdmittanceParams")
            p = self.params
            self._tau = self.DeclareVectorInputPort("tau", 2)
            self._q0 = self.DeclareVectorInputPort("q0", 2)
            self._q0_dot = self.DeclareVectorInputPort("q0_dot", 2)
            self._alpha = self.DeclareVectorInputPort("alpha", 2)
            self._state_index = self.DeclareDiscreteState(
                BasicVector_[T](np.concatenate([p.theta_d_init, p.tau_init]))
            )
            if p.fault_monitor:
                self._fault_index = self.DeclareDiscreteState(BasicVector_[T](np.zeros(2)))
            self.DeclarePeriodicDiscreteUpdateEvent(p.T, 0.0, self._update)
            self._theta_d = self.DeclareVectorOutputPort(
                "theta_d", 2, self._calc_theta_d, prerequisites_of_calc={self.xd_ticket()}
            )
            self._p_BCom_d = self.DeclareVectorOutputPort(
                "p_BCom_d", 3, self._calc_p_BCom_d, prerequisites_of_calc={self.xd_ticket()}
            )
            if p.fault_monitor:
                self._fault = self.DeclareVectorOutputPort(
                    "fault", 1, self._calc_fault, prerequisites_of_calc={self.xd_ticket()}
                )
                self._fault_count = self.DeclareVectorOutputPort(
                    "fault_count", 1, self._calc_fault_count,
                    prerequisites_of_calc={self.xd_ticket()},
                )
            K_d, B_d = np.array(p.K_d), np.array(p.B_d)
            self._K_d, self._B_d, self._K_s = K_d, B_d, np.array(p.K_s)
            self._mgl = p.m * p.g * p.l
            self._gain_A = p.T / (K_d * p.T + B_d)  # T / (K_d T + B_d), eq. (11)
            self._gain_prev = B_d / (K_d * p.T + B_d)  # B_d / (K_d T + B_d), eq. (11)
            # The same numbers as Python floats, for the float path.
            self._K_d_f, self._B_d_f, self._K_s_f = K_d.tolist(), B_d.tolist(), p.K_s
            self._gain_A_f, self._gain_prev_f = self._gain_A.tolist(), self._gain_prev.tolist()

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, converter=converter)

        # ---- ports --------------------------------------------------------------------------
        def get_tau_input_port(self):
            return self._tau

        def get_q0_input_port(self):
            return self._q0

        def get_q0_dot_input_port(self):
            return self._q0_dot

        def get_alpha_input_port(self):
            return self._alpha

        def get_theta_d_output_port(self):
            return self._theta_d

        def get_p_BCom_d_output_port(self):
            return self._p_BCom_d

        def get_fault_output_port(self):
            """The fault flag (only with ``params.fault_monitor``)."""
            return self._fault

        def get_fault_count_output_port(self):
            """The fault count (only with ``params.fault_monitor``)."""
            return self._fault_count

        # ---- state --------------------------------------------------------------------------
        def set_initial_state(self, context, theta_d=None, tau=None):
            """Set ``theta_d(i-1)`` [rad] and/or ``tau(i-1)`` [N m] (each 2, ``[x, y]``)."""
            x = context.get_discrete_state(self._state_index).CopyToVector()
            if theta_d is not None:
                x[0:2] = np.asarray(theta_d).reshape(2)
            if tau is not None:
                x[2:4] = np.asarray(tau).reshape(2)
            context.SetDiscreteState(self._state_index, x)

        def _update_float(self, context, discrete_state):
            """:meth:`_update` for floats, per axis with Python floats (same expressions)."""
            p = self.params
            theta_x, theta_y, tau_x_prev, tau_y_prev = (
                context.get_discrete_state(self._state_index).get_value().tolist()
            )
            tau = self._tau.Eval(context).tolist()
            q0 = self._q0.Eval(context).tolist()
            q0_dot = self._q0_dot.Eval(context).tolist()
            alpha = self._alpha.Eval(context).tolist()
            faulty = not math.isfinite(sum(tau) + sum(q0) + sum(q0_dot) + sum(alpha))
            if faulty:  # a sum is not finite iff a term is not (or the terms overflow)
                faulty = not all(math.isfinite(v) for v in (*tau, *q0, *q0_dot, *alpha))
            if p.fault_monitor:
                count = float(context.get_discrete_state(self._fault_index).get_value()[1])
                discrete_state.get_mutable_vector(self._fault_index).set_value(
                    [float(faulty), count + float(faulty)]
                )
            if faulty:  # hold the state: the last valid outputs
                discrete_state.get_mutable_vector(self._state_index).set_value(
                    [theta_x, theta_y, tau_x_prev, tau_y_prev]
                )
                return
            theta = []
            for i, theta_prev, tau_prev in ((0, theta_x, tau_x_prev), (1, theta_y, tau_y_prev)):
                K_d, B_d, K_s = self._K_d_f[i], self._B_d_f[i], self._K_s_f[i]
                tau_dot = (tau[i] - tau_prev) / p.T
                if p.compliant:
                    tau_g = self._mgl * math.sin(theta_prev - tau[i] / K_s + alpha[i])  # (14)
                    A = (
                        K_d * q0[i]
                        + B_d * q0_dot[i]
                        + (K_d - K_s) / K_s * tau[i]
                        + B_d / K_s * tau_dot
                        - tau_g
                    )  # (12)
                else:
                    tau_g = self._mgl * math.sin(theta_prev + alpha[i])  # (14), K_s -> inf
                    A = K_d * q0[i] + B_d * q0_dot[i] - tau[i] - tau_g  # (13)
                theta.append(self._gain_A_f[i] * A + self._gain_prev_f[i] * theta_prev)  # (11)
            discrete_state.get_mutable_vector(self._state_index).set_value([*theta, *tau])

        def _update(self, context, discrete_state):
            if T is float:
                self._update_float(context, discrete_state)
                return
            p = self.params
            x = context.get_discrete_state(self._state_index).CopyToVector()
            theta_prev, tau_prev = x[0:2], x[2:4]
            tau = self._tau.Eval(context)
            q0 = self._q0.Eval(context)
            q0_dot = self._q0_dot.Eval(context)
            alpha = self._alpha.Eval(context)
            faulty = not all_finite(tau, q0, q0_dot, alpha)
            if p.fault_monitor:
                count = scalar_value(context.get_discrete_state(self._fault_index)[1])
                discrete_state.get_mutable_vector(self._fault_index).set_value(
                    constants(T, [float(faulty), count + float(faulty)])
                )
            if faulty:  # hold the state: the last valid outputs
                discrete_state.get_mutable_vector(self._state_index).set_value(x)
                return
            tau_dot = (tau - tau_prev) / p.T
            K_d, B_d, K_s = self._K_d, self._B_d, self._K_s
            if p.compliant:
                tau_g = self._mgl * np.sin(theta_prev - tau / K_s + alpha)  # (14)
                A = (
                    K_d * q0
                    + B_d * q0_dot
                    + (K_d - K_s) / K_s * tau
                    + B_d / K_s * tau_dot
                    - tau_g
                )  # (12)
            else:
                tau_g = self._mgl * np.sin(theta_prev + alpha)  # (14) with K_s -> inf
                A = K_d * q0 + B_d * q0_dot - tau - tau_g  # (13)
            theta = self._gain_A * A + self._gain_prev * theta_prev  # (11)
            discrete_state.get_mutable_vector(self._state_index).set_value(
                np.concatenate([theta, tau])
            )

        def _calc_theta_d(self, context, output):
            x = context.get_discrete_state(self._state_index).CopyToVector()
            output.SetFromVector(x[0:2])

        def _calc_p_BCom_d(self, context, output):
            if T is float:
                theta_x, theta_y = context.get_discrete_state(self._state_index).get_value()[0:2]
                tan_x, tan_y = math.tan(theta_x), math.tan(theta_y)
                z_d = self.params.l / math.sqrt(1.0 + tan_x * tan_x + tan_y * tan_y)  # (15)
                output.SetFromVector([z_d * tan_y, z_d * (-tan_x), z_d])
                return
            theta = context.get_discrete_state(self._state_index).CopyToVector()[0:2]
            tan_x, tan_y = np.tan(theta[0]), np.tan(theta[1])
            z_d = self.params.l / np.sqrt(1.0 + tan_x * tan_x + tan_y * tan_y)  # (15)
            output.SetFromVector(np.array([z_d * tan_y, z_d * (-tan_x), z_d]))

        def _calc_fault(self, context, output):
            output.SetFromVector(context.get_discrete_state(self._fault_index).CopyToVector()[0:1])

        def _calc_fault_count(self, context, output):
            output.SetFromVector(context.get_discrete_state(self._fault_index).CopyToVector()[1:2])

    return Impl


#: The float instantiation; ``DiscreteAdmittance(params)``.
DiscreteAdmittance = DiscreteAdmittance_[None]

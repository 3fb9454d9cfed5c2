r"""The reduced model of the paper's Fig. 3: a 1-DOF compliant inverted pendulum, eq. (3), closed
by the same :class:`~slopebal_drake.systems.discrete_admittance.DiscreteAdmittance` the robot uses,
and the ideal virtual spring-damper of eq. (4) that the closed loop is meant to replicate, eq. (5).

Signs (``docs/design.md``): ``q`` is the COM angle about one
axis of the base frame B (``q > 0`` leans the COM forward for the sagittal axis, toward -y for
the lateral axis); gravity ``tau_g = m g l sin(q + alpha)`` pushes toward increasing ``q``; the
measured torque ``tau = -K_s (q - theta_d)`` is the torque the base applies to the pendulum
(eq. 7, the F/T convention of eq. 16).

Timing.  Everything is discrete with the one period ``T`` and the same offset 0, so the
Simulator runs the plant and the controller updates simultaneously at each tick ``t_k = k T``
from the values before the tick:

- plant :class:`CompliantPendulum`: ``x_{k+1} = f(x_k, theta_d applied at k, tau_ext_k, alpha_k)``;
- admittance: reads ``tau_k = K_s (theta_d applied at k - q_k)`` and computes ``theta_d(k)``,
  which the plant applies over the *next* period (the admittance output is its state).

So the command computed from the measurement at ``t_k`` acts on ``[t_{k+1}, t_{k+2})``: one
period of computation delay, as on the robot (the reference is sent to the joint controllers
for the next cycle).  An optional :class:`SensingDelay` adds ``d`` more periods on the F/T path.

Plant integration (documented choice): semi-implicit (symplectic) Euler at ``T``::

    q_ddot_k  = (tau_ext_k + m g l sin(q_k + alpha_k) + K_s (theta_d_k - q_k)) / I
    q_dot_k+1 = q_dot_k + T q_ddot_k
    q_k+1     = q_k + T q_dot_k+1

with ``theta_d_k``, ``tau_ext_k``, ``alpha_k`` held over the period (zero-order hold).  Its
linearisation about upright (``q = alpha = 0``), with ``a = T / I`` and ``k = m g l - K_s``::

    [q; q_dot]_k+1 = [[1 + T a k, T], [a k, 1]] [q; q_dot]_k + [T a; a] (K_s theta_d_k + tau_ext_k)

:func:`closed_form_state_space` writes the whole loop out this way; the tests derive it again by
hand and compare it with the Drake linearisation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.math import sin
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector_, Diagram, DiagramBuilder, LeafSystem_
from pydrake.systems.primitives import (
    ConstantVectorSource,
    Linearize,
    LogVectorOutput,
    MatrixGain,
    TrajectorySource,
)
from pydrake.systems.primitives import LinearSystem as _LinearSystem
from pydrake.systems.scalar_conversion import TemplateSystem
from pydrake.trajectories import PiecewisePolynomial

from slopebal_drake.analysis.linearization import (
    discrete_linearization,
    state_offsets,
)
from slopebal_drake.systems.discrete_admittance import (
    COM_HEIGHT_DEFAULT,
    K_S_IDENTIFIED,
    ROBOT_MASS_DEFAULT,
    AdmittanceParams,
    DiscreteAdmittance,
)

AXES = ("x", "y")  # two-axis vectors are [x (lateral), y (sagittal)]
AXIS_NAMES = {"x": "lateral", "y": "sagittal"}

# The paper's gains (Sec. III) per axis: (K_d [N m/rad], B_d [N m s/rad]).
PAPER_GAINS: dict[str, tuple[float, float]] = {"y": (110.0, 50.0), "x": (225.0, 135.0)}


@dataclass(frozen=True)
class ReducedModelParams:
    """Parameters of the reduced model (Fig. 3) about one axis of B.

    Defaults: the paper's sagittal gains, and the robot-level pendulum the controller assumes:
    ``m``, ``l`` and ``K_s`` are the defaults of ``slopebal_drake.systems.discrete_admittance``
    (``ROBOT_MASS_DEFAULT`` ~31.5 kg, ``COM_HEIGHT_DEFAULT`` ~0.53 m, and the per-axis
    ``K_S_IDENTIFIED["series_elastic"]`` identified on the simulated robot), so this model
    follows them.  ``I = m l^2 + I_c`` with a small ``I_c`` = 1 kg m^2 about the COM (Table I:
    ``I = I_c + m r^2``), about 9.8 kg m^2.  ``K_s > K_d`` (the paper's design condition) holds
    for both axes' defaults; it is not enforced here, so that stability maps can cross it (the
    Drake diagram needs a valid :class:`AdmittanceParams`, which enforces it).

    Attributes:
        axis: ``"y"`` (sagittal, about B_y) or ``"x"`` (lateral, about B_x): the admittance
            channel the pendulum is connected to; the other channel is fed zeros.
        m: pendulum mass [kg].
        l: pivot-to-COM length [m].
        I_c: inertia about the COM [kg m^2].
        K_s: series stiffness between ``theta_d`` and ``q`` [N m/rad].
        K_d: desired (virtual) stiffness [N m/rad].
        B_d: desired (virtual) damping [N m s/rad].
        T: control (and plant) period [s].
        g: gravity [m/s^2].
        K_s_plant: the plant's true stiffness [N m/rad] if it differs from the ``K_s`` the
            controller assumes (None: the same), for robustness to a mis-identified ``K_s``.
    """

    axis: str = "y"
    m: float = ROBOT_MASS_DEFAULT  # [kg]
    l: float = COM_HEIGHT_DEFAULT  # [m]
    I_c: float = 1.0  # [kg m^2]
    K_s: float = K_S_IDENTIFIED["series_elastic"][1]  # [N m/rad], sagittal (identified)
    K_d: float = PAPER_GAINS["y"][0]  # [N m/rad], Sec. III
    B_d: float = PAPER_GAINS["y"][1]  # [N m s/rad], Sec. III
    T: float = 1e-3  # [s]
    g: float = 9.81  # [m/s^2]
    K_s_plant: float | None = None  # [N m/rad], None: = K_s

    def __post_init__(self):
        if self.axis not in AXES:
            raise ValueError(f"ReducedModelParams.axis must be 'x' or 'y' (got {self.axis!r})")
        for name in ("m", "l", "K_s", "T", "g"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"ReducedModelParams.{name} must be finite and > 0 (got {v!r})")
            object.__setattr__(self, name, v)
        for name in ("I_c", "K_d", "B_d"):
            v = float(getattr(self, name))
            if not math.isfinite(v):
                raise ValueError(f"ReducedModelParams.{name} must be finite (got {v!r})")
            object.__setattr__(self, name, v)
        if self.I_c < 0.0:
            raise ValueError(f"ReducedModelParams.I_c must be >= 0 (got {self.I_c!r})")
        if self.K_s_plant is not None:
            v = float(self.K_s_plant)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"ReducedModelParams.K_s_plant must be finite and > 0 (got {v!r})")
            object.__setattr__(self, "K_s_plant", v)

    @classmethod
    def paper(cls, axis: str = "y", **overrides) -> ReducedModelParams:
        """The paper's gains for ``axis`` (110/50 sagittal, 225/135 lateral) and that axis' K_s."""
        if axis not in AXES:
            raise ValueError(f"axis must be 'x' or 'y' (got {axis!r})")
        K_d, B_d = PAPER_GAINS[axis]
        K_s = K_S_IDENTIFIED["series_elastic"][AXES.index(axis)]
        return cls(**{"axis": axis, "K_d": K_d, "B_d": B_d, "K_s": K_s, **overrides})

    def replace(self, **changes) -> ReducedModelParams:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    @property
    def I(self) -> float:  # noqa: E743
        """Inertia about the pivot ``m l^2 + I_c`` [kg m^2]."""
        return self.m * self.l**2 + self.I_c

    @property
    def K_s_true(self) -> float:
        """The plant's stiffness: ``K_s_plant`` if given, else ``K_s`` [N m/rad]."""
        return self.K_s if self.K_s_plant is None else self.K_s_plant

    @property
    def mgl(self) -> float:
        """Gravity stiffness ``m g l`` [N m/rad]."""
        return self.m * self.g * self.l

    @property
    def axis_index(self) -> int:
        """0 for ``"x"``, 1 for ``"y"``."""
        return AXES.index(self.axis)

    @property
    def damping_ratio(self) -> float:
        """Damping ratio of the virtual system (4): ``B_d / (2 sqrt(K_d I))`` [-] (K_d > 0)."""
        return self.B_d / (2.0 * math.sqrt(self.K_d * self.I))

    def admittance_params(self) -> AdmittanceParams:
        """The :class:`AdmittanceParams` of the loop: the same gains on both channels.

        Raises:
            ValueError: (from AdmittanceParams) unless ``0 < K_d < K_s`` and ``B_d > 0``.
        """
        return AdmittanceParams(
            K_d=(self.K_d, self.K_d),
            B_d=(self.B_d, self.B_d),
            K_s=(self.K_s, self.K_s),
            m=self.m,
            l=self.l,
            T=self.T,
            g=self.g,
            compliant=True,
        )


# ---- systems -----------------------------------------------------------------------------------


@TemplateSystem.define("CompliantPendulum_")
def CompliantPendulum_(T):
    """Scalar-type template of :class:`CompliantPendulum` (float, AutoDiffXd, Expression)."""

    class Impl(LeafSystem_[T]):
        r"""The 1-DOF compliant inverted pendulum of eq. (3), discrete at period ``params.T``.

        .. pydrake_system::

            name: CompliantPendulum
            input_ports:
            - theta_d
            - tau_ext
            - alpha
            output_ports:
            - state
            - tau

        ``I q'' = tau_ext + m g l sin(q + alpha) + K_s (theta_d - q)`` (eq. 3, real damping B of
        eq. 1 neglected), integrated by semi-implicit Euler (see the module docstring).

        Input ports (scalars, about the chosen axis of B):

        - ``theta_d`` (1): spring reference angle [rad] (the admittance output).
        - ``tau_ext`` (1): external torque on the pendulum [N m].
        - ``alpha`` (1): terrain inclination [rad].

        Output ports:

        - ``state`` (2): ``[q [rad], q_dot [rad/s]]`` (the discrete state, no feedthrough).
        - ``tau`` (1): measured torque ``-K_s (q - theta_d)`` [N m], the torque the base applies
          to the pendulum (eq. 7); direct feedthrough from ``theta_d`` (the spring acts
          instantly).

        Args:
            params: :class:`ReducedModelParams` (uses m, l, I_c, ``K_s_true``, T, g).
        """

        def _construct(self, params: ReducedModelParams | None = None, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self.params = ReducedModelParams() if params is None else params
            p = self.params
            self._theta_d = self.DeclareVectorInputPort("theta_d", 1)
            self._tau_ext = self.DeclareVectorInputPort("tau_ext", 1)
            self._alpha = self.DeclareVectorInputPort("alpha", 1)
            self._state_index = self.DeclareDiscreteState(BasicVector_[T](np.zeros(2)))
            self.DeclarePeriodicDiscreteUpdateEvent(p.T, 0.0, self._update)
            self._state = self.DeclareStateOutputPort("state", self._state_index)
            self._tau = self.DeclareVectorOutputPort(
                "tau",
                1,
                self._calc_tau,
                prerequisites_of_calc={self.xd_ticket(), self._theta_d.ticket()},
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, converter=converter)

        def get_theta_d_input_port(self):
            return self._theta_d

        def get_tau_ext_input_port(self):
            return self._tau_ext

        def get_alpha_input_port(self):
            return self._alpha

        def get_state_output_port(self):
            return self._state

        def get_tau_output_port(self):
            return self._tau

        def set_state(self, context, q: float, q_dot: float) -> None:
            """Set ``q`` [rad] and ``q_dot`` [rad/s] in this system's context."""
            context.SetDiscreteState(self._state_index, np.array([q, q_dot]))

        def _update(self, context, discrete_state):
            p = self.params
            x = context.get_discrete_state(self._state_index).CopyToVector()
            q, q_dot = x[0], x[1]
            theta_d = self._theta_d.Eval(context)[0]
            tau_ext = self._tau_ext.Eval(context)[0]
            alpha = self._alpha.Eval(context)[0]
            q_ddot = (tau_ext + p.mgl * sin(q + alpha) + p.K_s_true * (theta_d - q)) / p.I
            q_dot_next = q_dot + p.T * q_ddot
            q_next = q + p.T * q_dot_next
            discrete_state.get_mutable_vector(self._state_index).set_value(
                np.array([q_next, q_dot_next])
            )

        def _calc_tau(self, context, output):
            q = context.get_discrete_state(self._state_index).GetAtIndex(0)
            theta_d = self._theta_d.Eval(context)[0]
            output.SetFromVector(np.array([-self.params.K_s_true * (q - theta_d)]))

    return Impl


#: The float instantiation; ``CompliantPendulum(params)``.
CompliantPendulum = CompliantPendulum_[None]


@TemplateSystem.define("SensingDelay_")
def SensingDelay_(T):
    """Scalar-type template of :class:`SensingDelay`."""

    class Impl(LeafSystem_[T]):
        """A delay of exactly ``periods`` samples on a vector signal (a shift register).

        .. pydrake_system::

            name: SensingDelay
            input_ports:
            - u
            output_ports:
            - y

        State ``[u(k-1), ..., u(k-d)]`` (``d = periods`` blocks of ``size``); output
        ``y(k) = u(k-d)`` (no feedthrough).  Unlike ``DiscreteTimeDelay(T, d, n)``, which in a
        loop of simultaneous updates delays the sample sequence by ``d + 1`` periods (measured),
        this adds exactly ``d``.

        Args:
            period: update period [s].
            periods: number of samples of delay, >= 1.
            size: signal size.
        """

        def _construct(self, period: float, periods: int, size: int = 1, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            if int(periods) < 1:
                raise ValueError(f"SensingDelay.periods must be >= 1 (got {periods!r})")
            self.period, self.periods, self.size = float(period), int(periods), int(size)
            self._u = self.DeclareVectorInputPort("u", self.size)
            self._index = self.DeclareDiscreteState(
                BasicVector_[T](np.zeros(self.periods * self.size))
            )
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
            self._y = self.DeclareVectorOutputPort(
                "y", self.size, self._calc_y, prerequisites_of_calc={self.xd_ticket()}
            )

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.period, other.periods, other.size, converter=converter)

        def _update(self, context, discrete_state):
            x = context.get_discrete_state(self._index).CopyToVector()
            u = self._u.Eval(context)
            discrete_state.get_mutable_vector(self._index).set_value(
                np.concatenate([u, x[: -self.size]])
            )

        def _calc_y(self, context, output):
            x = context.get_discrete_state(self._index).CopyToVector()
            output.SetFromVector(x[-self.size :])

    return Impl


#: The float instantiation; ``SensingDelay(period, periods, size)``.
SensingDelay = SensingDelay_[None]


@TemplateSystem.define("VirtualSpringDamper_")
def VirtualSpringDamper_(T):
    """Scalar-type template of :class:`VirtualSpringDamper`."""

    class Impl(LeafSystem_[T]):
        r"""The ideal virtual system of eq. (4), continuous time.

        .. pydrake_system::

            name: VirtualSpringDamper
            input_ports:
            - tau_ext
            - q0
            - q0_dot
            output_ports:
            - state

        ``I q'' = tau_ext + K_d (q0 - q) + B_d (q0_dot - q_dot)``: gravity compensated, same
        inertia ``I`` as the pendulum, spring ``K_d`` and damper ``B_d`` to the equilibrium.

        Input ports: ``tau_ext`` (1) [N m], ``q0`` (1) [rad], ``q0_dot`` (1) [rad/s].
        Output port: ``state`` (2) ``[q [rad], q_dot [rad/s]]``.

        Args:
            params: :class:`ReducedModelParams` (uses I, K_d, B_d).
        """

        def _construct(self, params: ReducedModelParams | None = None, converter=None):
            LeafSystem_[T].__init__(self, converter=converter)
            self.params = ReducedModelParams() if params is None else params
            self._tau_ext = self.DeclareVectorInputPort("tau_ext", 1)
            self._q0 = self.DeclareVectorInputPort("q0", 1)
            self._q0_dot = self.DeclareVectorInputPort("q0_dot", 1)
            self._state_index = self.DeclareContinuousState(1, 1, 0)
            self._state = self.DeclareStateOutputPort("state", self._state_index)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, converter=converter)

        def get_state_output_port(self):
            return self._state

        def set_state(self, context, q: float, q_dot: float) -> None:
            """Set ``q`` [rad] and ``q_dot`` [rad/s] in this system's context."""
            context.SetContinuousState(np.array([q, q_dot]))

        def DoCalcTimeDerivatives(self, context, derivatives):
            p = self.params
            x = context.get_continuous_state_vector().CopyToVector()
            tau_ext = self._tau_ext.Eval(context)[0]
            q0 = self._q0.Eval(context)[0]
            q0_dot = self._q0_dot.Eval(context)[0]
            q_ddot = (tau_ext + p.K_d * (q0 - x[0]) + p.B_d * (q0_dot - x[1])) / p.I
            derivatives.get_mutable_vector().SetFromVector(np.array([x[1], q_ddot]))

    return Impl


#: The float instantiation; ``VirtualSpringDamper(params)``.
VirtualSpringDamper = VirtualSpringDamper_[None]


# ---- the closed loop ---------------------------------------------------------------------------


@dataclass
class ReducedLoop:
    """The built reduced-model diagram and handles to its parts.

    Exported ports of ``diagram``:

    - inputs ``tau_ext`` [N m], ``q0`` [rad], ``q0_dot`` [rad/s], ``alpha`` [rad] (scalars, the
      chosen axis); in the open-loop build also ``tau_in`` [N m]: the admittance's torque input
      for the chosen axis (the F/T feedback), left unconnected to the plant.
    - outputs ``state`` (``[q, q_dot]``), ``theta_d`` [rad] and ``tau`` [N m] (the measured
      torque as the admittance sees it, i.e. after the sensing delay).
    """

    diagram: Diagram
    params: ReducedModelParams
    plant: object
    admittance: object
    delay: object | None
    open_loop: bool


def make_reduced_loop(
    params: ReducedModelParams | None = None,
    *,
    sensing_delay_periods: int = 0,
    open_loop: bool = False,
) -> ReducedLoop:
    """Build the pendulum (3) closed by :class:`DiscreteAdmittance` at period ``T`` (Fig. 3).

    The admittance gets the same gains on both channels (:meth:`ReducedModelParams.
    admittance_params`); the pendulum is connected to channel ``params.axis`` and the other
    channel's inputs are zero, so that channel stays at rest (``theta_d = tau = 0``).  ``alpha``
    feeds both the plant's gravity and the admittance's estimate (14).

    Args:
        params: the model (default: paper sagittal gains).
        sensing_delay_periods: extra samples of delay on the F/T path (plant ``tau`` ->
            admittance ``tau``), >= 0.
        open_loop: if True, break the loop at the admittance's torque input: export it as
            ``tau_in`` and export the (delayed) measured torque as ``tau``.

    Returns:
        :class:`ReducedLoop`.
    """
    p = ReducedModelParams() if params is None else params
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("pendulum", CompliantPendulum(p))
    admittance = builder.AddNamedSystem(
        "admittance", DiscreteAdmittance(p.admittance_params())
    )
    delay = None
    if sensing_delay_periods:
        delay = builder.AddNamedSystem(
            "sensing_delay", SensingDelay(p.T, int(sensing_delay_periods), 1)
        )
    e = np.zeros((2, 1))
    e[p.axis_index, 0] = 1.0

    def to_two_axes(name):
        return builder.AddNamedSystem(f"{name}_to_axes", MatrixGain(e))

    # theta_d (2) -> the chosen channel (1).
    select = builder.AddNamedSystem("theta_d_select", MatrixGain(e.T))
    builder.Connect(admittance.get_theta_d_output_port(), select.get_input_port())
    builder.Connect(select.get_output_port(), plant.get_theta_d_input_port())
    # tau: plant -> (delay) -> admittance.
    tau_meas = plant.get_tau_output_port()
    if delay is not None:
        builder.Connect(tau_meas, delay.get_input_port())
        tau_meas = delay.get_output_port()
    tau_in = to_two_axes("tau")
    builder.Connect(tau_in.get_output_port(), admittance.get_tau_input_port())
    if open_loop:
        builder.ExportInput(tau_in.get_input_port(), "tau_in")
    else:
        builder.Connect(tau_meas, tau_in.get_input_port())
    builder.ExportInput(plant.get_tau_ext_input_port(), "tau_ext")
    for name, port in (
        ("q0", admittance.get_q0_input_port()),
        ("q0_dot", admittance.get_q0_dot_input_port()),
    ):
        gain = to_two_axes(name)
        builder.Connect(gain.get_output_port(), port)
        builder.ExportInput(gain.get_input_port(), name)
    alpha = builder.AddNamedSystem("alpha", MatrixGain(np.ones((1, 1))))  # fan-out
    alpha_axes = to_two_axes("alpha")
    builder.Connect(alpha.get_output_port(), plant.get_alpha_input_port())
    builder.Connect(alpha.get_output_port(), alpha_axes.get_input_port())
    builder.Connect(alpha_axes.get_output_port(), admittance.get_alpha_input_port())
    builder.ExportInput(alpha.get_input_port(), "alpha")
    builder.ExportOutput(plant.get_state_output_port(), "state")
    builder.ExportOutput(select.get_output_port(), "theta_d")
    builder.ExportOutput(tau_meas, "tau")
    diagram = builder.Build()
    diagram.set_name("reduced_model_open_loop" if open_loop else "reduced_model")
    return ReducedLoop(diagram, p, plant, admittance, delay, open_loop)


# ---- simulation --------------------------------------------------------------------------------


@dataclass(frozen=True)
class TorquePulse:
    """A rectangular external torque pulse on the pendulum.

    Attributes:
        t_start: start time [s] (use a multiple of T: the discrete plant samples at k T).
        duration: length [s] (a multiple of T).
        torque: torque during the pulse [N m].
    """

    t_start: float
    duration: float
    torque: float


def _tau_ext_trajectory(pulses: Sequence[TorquePulse], t_final: float) -> PiecewisePolynomial:
    """Zero-order-hold trajectory of the summed pulses, breakpoints at the pulse edges."""
    edges = {0.0, float(t_final) + 1.0}
    for pulse in pulses:
        edges.update((pulse.t_start, pulse.t_start + pulse.duration))
    breaks = np.array(sorted(edges))
    values = np.zeros((1, breaks.size))
    for i, t in enumerate(breaks):
        values[0, i] = sum(
            pulse.torque
            for pulse in pulses
            if pulse.t_start - 1e-12 <= t < pulse.t_start + pulse.duration - 1e-12
        )
    return PiecewisePolynomial.ZeroOrderHold(breaks, values)


def _sample_count(t_final: float, T: float) -> int:
    return int(round(t_final / T)) + 1


def simulate_reduced(
    params: ReducedModelParams | None = None,
    t_final: float = 3.0,
    *,
    pulses: Sequence[TorquePulse] = (),
    impulse: float = 0.0,
    q_init: float = 0.0,
    alpha: float = 0.0,
    q0: float | None = None,
    sensing_delay_periods: int = 0,
) -> dict[str, np.ndarray]:
    """Simulate the closed loop (pendulum + DiscreteAdmittance) with the Simulator.

    The initial state is at rest at ``q_init`` with the spring relaxed (``theta_d(-1) = q_init``
    so ``tau = 0`` at t = 0, and ``tau(-1) = 0``), plus an angular impulse ``impulse`` applied
    at t = 0 (initial velocity ``impulse / I``).

    Args:
        params: the model.
        t_final: duration [s].
        pulses: external torque pulses.
        impulse: angular impulse at t = 0 [N m s].
        q_init: initial angle [rad].
        alpha: constant terrain inclination [rad].
        q0: equilibrium fed to the admittance [rad] (default ``-alpha``, eq. 22).
        sensing_delay_periods: extra F/T delay [samples].

    Returns:
        log with ``t`` (N,) = ``k T`` [s] and ``q`` [rad], ``q_dot`` [rad/s], ``theta_d``
        [rad], ``tau`` [N m] (N,), each the value at ``t_k`` before that tick's update.
    """
    p = ReducedModelParams() if params is None else params
    q0 = -alpha if q0 is None else q0
    builder = DiagramBuilder()
    loop = make_reduced_loop(p, sensing_delay_periods=sensing_delay_periods)
    builder.AddNamedSystem("loop", loop.diagram)
    src = builder.AddNamedSystem("tau_ext", TrajectorySource(_tau_ext_trajectory(pulses, t_final)))
    builder.Connect(src.get_output_port(), loop.diagram.GetInputPort("tau_ext"))
    for name, value in (("q0", q0), ("q0_dot", 0.0), ("alpha", alpha)):
        const = builder.AddNamedSystem(name, ConstantVectorSource(np.array([value])))
        builder.Connect(const.get_output_port(), loop.diagram.GetInputPort(name))
    logs = {
        name: LogVectorOutput(loop.diagram.GetOutputPort(name), builder, publish_period=p.T)
        for name in ("state", "theta_d", "tau")
    }
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    loop.plant.set_state(
        loop.plant.GetMyMutableContextFromRoot(context), q_init, impulse / p.I
    )
    theta_init = np.zeros(2)
    theta_init[p.axis_index] = q_init
    loop.admittance.set_initial_state(
        loop.admittance.GetMyMutableContextFromRoot(context), theta_d=theta_init, tau=np.zeros(2)
    )
    n = _sample_count(t_final, p.T)
    simulator.AdvanceTo((n - 1) * p.T)
    out = {}
    for name, logger in logs.items():
        log = logger.FindLog(context)
        out["t"] = log.sample_times()[:n]
        data = log.data()[:, :n]
        if name == "state":
            out["q"], out["q_dot"] = data[0], data[1]
        else:
            out[name] = data[0]
    return out


def simulate_virtual_spring_damper(
    params: ReducedModelParams | None = None,
    t_final: float = 3.0,
    *,
    pulses: Sequence[TorquePulse] = (),
    impulse: float = 0.0,
    q_init: float = 0.0,
    q0: float = 0.0,
    accuracy: float = 1e-10,
) -> dict[str, np.ndarray]:
    """Simulate the ideal system (4) separately (continuous time, error-controlled RK3).

    Same disturbances as :func:`simulate_reduced`; sampled at ``t_k = k T``.

    Args:
        params: the model (uses I, K_d, B_d, T for the sampling).
        t_final: duration [s].
        pulses: external torque pulses.
        impulse: angular impulse at t = 0 [N m s] (initial velocity ``impulse / I``).
        q_init: initial angle [rad].
        q0: equilibrium [rad].
        accuracy: integrator target accuracy.

    Returns:
        log with ``t`` (N,) [s], ``q`` [rad], ``q_dot`` [rad/s].
    """
    p = ReducedModelParams() if params is None else params
    builder = DiagramBuilder()
    ideal = builder.AddNamedSystem("virtual_spring_damper", VirtualSpringDamper(p))
    src = builder.AddNamedSystem("tau_ext", TrajectorySource(_tau_ext_trajectory(pulses, t_final)))
    builder.Connect(src.get_output_port(), ideal.get_input_port(0))
    for i, value in ((1, q0), (2, 0.0)):
        const = builder.AddSystem(ConstantVectorSource(np.array([value])))
        builder.Connect(const.get_output_port(), ideal.get_input_port(i))
    logger = LogVectorOutput(ideal.get_state_output_port(), builder, publish_period=p.T)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    context = simulator.get_mutable_context()
    ideal.set_state(ideal.GetMyMutableContextFromRoot(context), q_init, impulse / p.I)
    n = _sample_count(t_final, p.T)
    simulator.AdvanceTo((n - 1) * p.T)
    log = logger.FindLog(context)
    return {"t": log.sample_times()[:n], "q": log.data()[0, :n], "q_dot": log.data()[1, :n]}


def virtual_energy(
    q: np.ndarray, q_dot: np.ndarray, params: ReducedModelParams, q0: float = 0.0
) -> np.ndarray:
    """Energy of the virtual system (4): ``0.5 I q_dot^2 + 0.5 K_d (q - q0)^2`` [J]."""
    return 0.5 * params.I * np.asarray(q_dot) ** 2 + 0.5 * params.K_d * (np.asarray(q) - q0) ** 2


def relative_rms_error(q: np.ndarray, q_ref: np.ndarray) -> float:
    """``rms(q - q_ref) / rms(q_ref)`` [-]."""
    q, q_ref = np.asarray(q), np.asarray(q_ref)
    return float(np.sqrt(np.mean((q - q_ref) ** 2)) / np.sqrt(np.mean(q_ref**2)))


# ---- linearisation -----------------------------------------------------------------------------

#: Names of the linear states of the reduced loop, in order (``d`` delay states at the end).
LINEAR_STATE_NAMES = ("q", "q_dot", "theta_d_prev", "tau_prev")


def closed_form_state_space(
    params: ReducedModelParams | None = None,
    *,
    sensing_delay_periods: int = 0,
    open_loop: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Closed-form discrete state space of the loop linearised about upright (q = alpha = 0).

    States ``[q, q_dot, theta_d(i-1), tau(i-1), s_1..s_d]`` where ``s_j`` = the measured torque
    ``j`` samples ago (the sensing delay), per (3) with semi-implicit Euler, (11), (12), (14).

    Args:
        params: the model (any ``K_d``, ``B_d``; not limited to ``K_d < K_s``).
        sensing_delay_periods: extra F/T delay ``d`` [samples].
        open_loop: if True, input = the admittance's torque input [N m] and output = the
            measured torque after the delay [N m] (the loop closes with input = output);
            if False, input = ``tau_ext`` [N m] and output = ``[q, q_dot]``.

    Returns:
        ``(A, B, C, D, T)``.
    """
    p = ReducedModelParams() if params is None else params
    d = int(sensing_delay_periods)
    n = 4 + d
    T, I, K_s, K_d, B_d, mgl = p.T, p.I, p.K_s, p.K_d, p.B_d, p.mgl
    K_sp = p.K_s_true  # the plant's spring (K_s is the controller's)
    a = T / I
    k = mgl - K_sp
    iq, iv, ith, itau = 0, 1, 2, 3
    A = np.zeros((n, n))
    # plant, theta_d applied = theta_d(i-1) (admittance state).
    A[iq, [iq, iv, ith]] = [1.0 + T * a * k, T, T * a * K_sp]
    A[iv, [iq, iv, ith]] = [a * k, 1.0, a * K_sp]
    B_ext = np.zeros(n)
    B_ext[[iq, iv]] = [T * a, a]
    # measured torque at the plant, and as the admittance sees it.
    tau_plant = np.zeros(n)
    tau_plant[[iq, ith]] = [-K_sp, K_sp]
    tau_seen = tau_plant.copy() if d == 0 else np.eye(n)[4 + d - 1]
    # admittance (11), (12), (14) linearised, with u = its torque input.
    g_A = T / (K_d * T + B_d)
    g_prev = B_d / (K_d * T + B_d)
    c_tau = (K_d - K_s) / K_s + B_d / (K_s * T) + mgl / K_s  # coefficient of tau(i) in A(i)
    row_theta = np.zeros(n)
    row_theta[ith] = g_prev - g_A * mgl  # B_d/(...) theta(i-1) - T/(...) m g l theta(i-1)
    row_theta[itau] = -g_A * B_d / (K_s * T)
    A[ith] = row_theta
    if d:
        A[4] = tau_plant  # s_1 <- tau(k)
        for j in range(1, d):
            A[4 + j, 4 + j - 1] = 1.0
    B_u = np.zeros(n)
    B_u[ith] = g_A * c_tau
    B_u[itau] = 1.0
    if open_loop:
        B = B_u.reshape(n, 1)
        C = tau_seen.reshape(1, n)
        D = np.zeros((1, 1))
    else:
        A = A + np.outer(B_u, tau_seen)
        B = B_ext.reshape(n, 1)
        C = np.eye(n)[[iq, iv]]
        D = np.zeros((2, 1))
    return A, B, C, D, T


@dataclass(frozen=True)
class FastMode:
    """The loop's fast oscillatory mode, as a continuous-time rate.

    Attributes:
        growth_rate_per_s: ``Re(ln z) / T`` [1/s] (> 0: the loop is unstable).
        frequency_rad_s: ``|Im(ln z)| / T`` [rad/s].
        max_abs_eig: ``|z|`` of that eigenvalue [-].
    """

    growth_rate_per_s: float
    frequency_rad_s: float
    max_abs_eig: float


def fast_mode(params: ReducedModelParams | None = None) -> FastMode:
    """The closed loop's fastest-oscillating eigenvalue, from :func:`closed_form_state_space`.

    This is the mode that decides the reduced model's stability at the paper's gains (its
    other modes are the virtual system's and are damped); :func:`fast_mode_asymptote` gives
    it in closed form for small ``T``.
    """
    p = ReducedModelParams() if params is None else params
    A, _, _, _, T = closed_form_state_space(p, open_loop=False)
    z = np.linalg.eigvals(A).astype(complex)
    s = np.log(z) / T
    i = int(np.argmax(np.abs(s.imag)))
    return FastMode(float(s[i].real), float(abs(s[i].imag)), float(abs(z[i])))


def fast_mode_asymptote(params: ReducedModelParams | None = None) -> FastMode:
    r"""The fast mode of (3) closed by (11), (12), (14), to first order in ``T`` (derived).

    The backward differences of ``theta_d`` in (10) and of ``tau`` in (12) make the discrete
    law a second-order difference equation in ``theta_d``.  With the measured torque
    ``tau(i) = r K_s (theta_d(i-1) - q)``, ``r = K_s_plant / K_s``, it reads::

        (B_d + T K_d) theta(i) - [B_d (1 + r) - T c] theta(i-1) + r B_d theta(i-2)
            = -r B_d (q(i) - q(i-1)) + T (terms in q),       c = r (K_s - K_d) + m g l (1 - r)

    On its own (``q`` frozen) its two roots multiply to ``r B_d / (B_d + T K_d)``: a pair at
    ``|z| = sqrt(r B_d / (B_d + T K_d))``, i.e. a growth rate
    ``ln(r) / (2 T) - K_d / (2 B_d)``, oscillating at ``w = sqrt(K_s_plant / (B_d T))``
    (``B_d T w^2`` balances the spring).  The pendulum is driven by that oscillation through
    its spring, ``I q_ddot ~ K_s_plant theta``, and the right-hand side feeds its velocity back
    through the virtual damper (the ``B_d tau_dot / K_s`` term of (12)):
    ``-r B_d q_dot = -r B_d K_s_plant theta / (I s)``, which at ``s ~ j w`` is in phase with
    ``theta``'s rate and adds ``r B_d / (2 I)``.  So, for ``T -> 0``::

        sigma = ln(r) / (2 T) + r B_d / (2 I) - K_d / (2 B_d)

    With the plant's stiffness matched (``r = 1``) this is ``(B_d^2 - K_d I) / (2 I B_d)``:
    to first order in ``T`` the loop is unstable exactly when ``B_d > sqrt(K_d I)``, a virtual
    damping ratio above 1/2, whatever ``T``, ``K_s`` and ``m g l``; a faster loop only raises
    the mode's frequency.  The expansion misses a low-damping limit of a finite ``T``: below
    about ``B_d = T (K_s - K_d) / 4`` the pair aliases to a real eigenvalue
    below -1 (at 1 ms: lateral unstable for ``B_d`` < 4.34, sagittal below 0.11).  A plant
    stiffer than the controller's ``K_s`` (``r > 1``) adds
    ``ln(r) / (2 T)``, which a faster loop makes larger.  ``tests/test_reduced_model.py``
    checks the formula against the state space's eigenvalues.
    """
    p = ReducedModelParams() if params is None else params
    if p.B_d <= 0.0:
        raise ValueError(f"fast_mode_asymptote needs B_d > 0 (got {p.B_d!r}): the mode's "
                         "frequency is sqrt(K_s_plant / (B_d T))")
    r = p.K_s_true / p.K_s
    sigma = math.log(r) / (2.0 * p.T) + r * p.B_d / (2.0 * p.I) - p.K_d / (2.0 * p.B_d)
    w = math.sqrt(p.K_s_true / (p.B_d * p.T))
    return FastMode(sigma, w, math.exp(sigma * p.T))


def _axis_state_indices(loop: ReducedLoop, context) -> np.ndarray:
    """Indices, in the diagram's packed discrete state, of the linear states of the used axis."""
    offsets = state_offsets(loop.diagram, context)
    i_p = offsets[loop.plant.get_name()]
    i_a = offsets[loop.admittance.get_name()]
    ax = loop.params.axis_index
    idx = [i_p, i_p + 1, i_a + ax, i_a + 2 + ax]
    if loop.delay is not None:
        i_d = offsets[loop.delay.get_name()]
        idx += list(range(i_d, i_d + loop.delay.periods))
    return np.array(idx)


def linearize_reduced(
    params: ReducedModelParams | None = None,
    *,
    sensing_delay_periods: int = 0,
    open_loop: bool = True,
    method: str = "autodiff",
) -> _LinearSystem:
    """Linearise the Drake reduced-model diagram about upright (q = alpha = q0 = 0, at rest).

    The diagram has two (three with a delay) discrete state groups, so it is not a
    difference-equation system and Drake's ``Linearize`` of the whole diagram is not allowed
    (it would abort with ``SystemExit``; :func:`discrete_linearization` checks first).
    Methods:

    - ``"autodiff"``: exact Jacobian of the diagram's one-period discrete map (AutoDiffXd of
      ``EvalUniquePeriodicDiscreteUpdate`` on ``diagram.ToAutoDiffXd()``).
    - ``"simulator_fd"``: central finite differences of a one-period Simulator step.
    - ``"blockwise"``: Drake's ``Linearize`` of each block (each is a difference-equation
      system), interconnected as the Simulator runs them (simultaneous updates).

    The unused admittance channel is an independent stable subsystem (fed zeros); its states
    are checked to be decoupled and removed, so the result has the states of
    :func:`closed_form_state_space`: ``[q, q_dot, theta_d(i-1), tau(i-1), delay...]``.

    Args:
        params: the model (must make a valid AdmittanceParams: ``0 < K_d < K_s``, ``B_d > 0``).
        sensing_delay_periods: extra F/T delay [samples].
        open_loop: as in :func:`closed_form_state_space` (input ``tau_in``, output ``tau``;
            or input ``tau_ext``, output ``state``).
        method: ``"autodiff"``, ``"simulator_fd"`` or ``"blockwise"``.

    Returns:
        a discrete ``LinearSystem`` (period T).
    """
    p = ReducedModelParams() if params is None else params
    if method == "blockwise":
        return _linearize_blockwise(p, sensing_delay_periods, open_loop)
    loop = make_reduced_loop(p, sensing_delay_periods=sensing_delay_periods, open_loop=open_loop)
    diagram = loop.diagram
    context = diagram.CreateDefaultContext()
    for name in ("tau_ext", "q0", "q0_dot", "alpha") + (("tau_in",) if open_loop else ()):
        diagram.GetInputPort(name).FixValue(context, np.zeros(1))
    in_name, out_name = ("tau_in", "tau") if open_loop else ("tau_ext", "state")
    full = discrete_linearization(
        diagram,
        context,
        input_port=diagram.GetInputPort(in_name),
        output_port=diagram.GetOutputPort(out_name),
        method=method,
    )
    idx = _axis_state_indices(loop, context)
    A, B, C, D = full.A(), full.B(), full.C(), full.D()
    rest = np.setdiff1d(np.arange(A.shape[0]), idx)
    coupling = max(
        np.abs(A[np.ix_(idx, rest)]).max(initial=0.0),
        np.abs(A[np.ix_(rest, idx)]).max(initial=0.0),
        np.abs(B[rest]).max(initial=0.0),
        np.abs(C[:, rest]).max(initial=0.0),
    )
    if coupling > 1e-9 * max(1.0, np.abs(A).max()):
        raise RuntimeError(f"unused admittance channel is coupled to the loop ({coupling:g})")
    return _LinearSystem(A[np.ix_(idx, idx)], B[idx], C[:, idx], D, full.time_period())


def _linearize_blockwise(p: ReducedModelParams, delay: int, open_loop: bool) -> _LinearSystem:
    """Drake ``Linearize`` of the pendulum, the admittance and the delay, then interconnected."""
    ax = p.axis_index
    # pendulum: input theta_d, output tau (and state for the closed-loop output).
    plant = CompliantPendulum(p)
    pc = plant.CreateDefaultContext()
    for port in (plant.get_theta_d_input_port(), plant.get_tau_ext_input_port(),
                 plant.get_alpha_input_port()):
        port.FixValue(pc, np.zeros(1))
    lin_p = Linearize(
        plant,
        pc,
        input_port_index=plant.get_theta_d_input_port().get_index(),
        output_port_index=plant.get_tau_output_port().get_index(),
    )
    lin_pe = Linearize(
        plant,
        pc,
        input_port_index=plant.get_tau_ext_input_port().get_index(),
        output_port_index=plant.get_state_output_port().get_index(),
    )
    # admittance: input tau (2), output theta_d (2); keep the used channel.
    adm = DiscreteAdmittance(p.admittance_params())
    ac = adm.CreateDefaultContext()
    for port in (adm.get_tau_input_port(), adm.get_q0_input_port(), adm.get_q0_dot_input_port(),
                 adm.get_alpha_input_port()):
        port.FixValue(ac, np.zeros(2))
    lin_a = Linearize(
        adm,
        ac,
        input_port_index=adm.get_tau_input_port().get_index(),
        output_port_index=adm.get_theta_d_output_port().get_index(),
    )
    ia = [ax, 2 + ax]
    Aa, Ba, Ca = lin_a.A()[np.ix_(ia, ia)], lin_a.B()[ia][:, [ax]], lin_a.C()[[ax]][:, ia]
    if np.abs(lin_a.D()).max() > 0.0:
        raise RuntimeError("DiscreteAdmittance is expected to have no feedthrough")
    Ap, Bp, Cp, Dp = lin_p.A(), lin_p.B(), lin_p.C(), lin_p.D()
    Bpe = lin_pe.B()
    # sensing delay (chain) as its own linearisation.
    if delay:
        dsys = SensingDelay(p.T, delay, 1)
        dc = dsys.CreateDefaultContext()
        dsys.get_input_port().FixValue(dc, np.zeros(1))
        lin_d = Linearize(dsys, dc)
        Ad, Bd, Cd, Dd = lin_d.A(), lin_d.B(), lin_d.C(), lin_d.D()
    else:
        Ad, Bd, Cd, Dd = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.eye(1)
    n_p, n_a, n_d = 2, 2, Ad.shape[0]
    n = n_p + n_a + n_d
    sp, sa, sd = slice(0, 2), slice(2, 4), slice(4, n)
    # simultaneous update: plant input theta = Ca xa; measured y_p = Cp xp + Dp Ca xa;
    # delay input y_p; seen torque y = Cd xd + Dd y_p; admittance input u (open) or y.
    A = np.zeros((n, n))
    A[sp, sp] = Ap
    A[sp, sa] = Bp @ Ca
    A[sa, sa] = Aa
    A[sd, sp] = Bd @ Cp
    A[sd, sa] = Bd @ Dp @ Ca
    A[sd, sd] = Ad
    C_seen = np.zeros((1, n))
    C_seen[:, sp] = Dd @ Cp
    C_seen[:, sa] = Dd @ Dp @ Ca
    C_seen[:, sd] = Cd
    B_u = np.zeros((n, 1))
    B_u[sa] = Ba
    if open_loop:
        return _LinearSystem(A, B_u, C_seen, np.zeros((1, 1)), p.T)
    B = np.zeros((n, 1))
    B[sp] = Bpe
    C = np.zeros((2, n))
    C[:, sp] = np.eye(2)
    return _LinearSystem(A + B_u @ C_seen, B, C, np.zeros((2, 1)), p.T)

"""Linearise a discrete Drake system or diagram: the Jacobian of its one-period map.

Drake's ``Linearize`` takes a discrete system only if it is a difference-equation system: one
discrete state group and one periodic update. A loop of two stateful blocks (plant and controller)
has two groups, and calling ``Linearize`` on it aborts the interpreter with ``SystemExit`` (a C++
``DRAKE_DEMAND``). :func:`discrete_linearization` never calls it unless
``IsDifferenceEquationSystem()`` holds, and offers two methods that work on
any diagram whose discrete updates share one period:

- ``"autodiff"``: exact derivatives of the diagram's unique periodic discrete update
  (``ToAutoDiffXd()`` then ``EvalUniquePeriodicDiscreteUpdate``): what ``Linearize`` does
  internally, across all groups.  Needs every block to be scalar-convertible (TemplateSystem)
  and no abstract state (an unrestricted update, e.g. a MultibodyPlant with sampled output
  ports, would be missed: the trap of drake_notes Sec. 6).
- ``"simulator_fd"``: central finite differences of one Simulator period from the given
  context.  Works with any structure (Python blocks, unrestricted updates); the map includes
  exactly the event ordering the Simulator uses.  Only the discrete state (and the selected
  input) is perturbed: abstract state is reset to its value in ``context`` before each step and
  is not part of the linear state, so if it carries state-dependent samples (a MultibodyPlant
  with sampled output ports) make sure they are re-sampled (e.g. by the plant's initialization
  event in ``Simulator.Initialize()``) or build the plant with ``use_sampled_output_ports=False``.

The state is the concatenation of all discrete state groups in the diagram's order
(:func:`state_offsets` gives each leaf's offset).
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, InputPortSelection, OutputPortSelection, PortDataType
from pydrake.systems.primitives import Linearize, LinearSystem

METHODS = ("drake", "autodiff", "simulator_fd")


def state_offsets(system, context) -> dict[str, int]:
    """Offset of each leaf's discrete state in ``system``'s packed discrete state vector.

    Keys are leaf names, prefixed ``"<subdiagram>/"`` inside nested diagrams.
    """
    offsets: dict[str, int] = {}
    if isinstance(system, Diagram):
        _visit_nested(system, context, "", 0, offsets)
    else:
        offsets[system.get_name()] = 0
    return offsets


def _visit_nested(sys, ctx, prefix, start, offsets):
    for sub in sys.GetSystems():
        sub_ctx = sys.GetSubsystemContext(sub, ctx)
        if isinstance(sub, Diagram):
            start = _visit_nested(sub, sub_ctx, prefix + sub.get_name() + "/", start, offsets)
        else:
            offsets[prefix + sub.get_name()] = start
            start += _num_discrete(sub_ctx)
    return start


def _num_discrete(ctx) -> int:
    return sum(ctx.get_discrete_state(i).size() for i in range(ctx.num_discrete_state_groups()))


def _group_sizes(context) -> list[int]:
    return [
        context.get_discrete_state(i).size() for i in range(context.num_discrete_state_groups())
    ]


def _pack(discrete_values) -> np.ndarray:
    groups = [
        discrete_values.get_vector(i).CopyToVector() for i in range(discrete_values.num_groups())
    ]
    return np.concatenate(groups) if groups else np.zeros(0)


def _unpack_into(context, x, sizes) -> None:
    k = 0
    for i, m in enumerate(sizes):
        context.SetDiscreteState(i, x[k : k + m])
        k += m


def discrete_linearization(
    system,
    context,
    *,
    input_port=None,
    output_port=None,
    method: str = "autodiff",
    h: float = 1e-6,
    equilibrium_check_tolerance: float | None = 1e-6,
) -> LinearSystem:
    """The linearisation ``x+ = A x + B u``, ``y = C x + D u`` of a discrete system at ``context``.

    Args:
        system: a discrete System or Diagram (no continuous state); all its vector input ports
            must have values in ``context`` (fixed), abstract inputs unconnected or fixed.
        context: the operating point (state, time, fixed inputs); the time should be on the
            periodic update's grid.
        input_port: the vector input port giving ``u`` (None: no input, ``B``, ``D`` empty).
        output_port: the vector output port giving ``y`` (None: no output).
        method: ``"drake"`` (``Linearize``, only if the system is a difference-equation
            system, else ValueError, never ``SystemExit``), ``"autodiff"`` (exact, any
            number of groups) or ``"simulator_fd"`` (central differences of a Simulator period).
        h: relative finite-difference step (``"simulator_fd"``): ``h max(1, |x_j|)``.
        equilibrium_check_tolerance: raise RuntimeError if ``|x+ - x|`` at the operating point
            exceeds it (None: do not check), as ``Linearize`` does.

    Returns:
        a discrete ``LinearSystem`` with the period of the unique periodic update; its state is
        all discrete groups concatenated (see :func:`state_offsets`).

    Raises:
        ValueError: unknown method, continuous state, no unique periodic discrete update, or
            ``"drake"`` on a system that is not a difference-equation system, or ``"autodiff"``
            with abstract state.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS} (got {method!r})")
    if context.num_continuous_states() != 0:
        raise ValueError("discrete_linearization: the system has continuous state")
    attr = system.GetUniquePeriodicDiscreteUpdateAttribute()
    if attr is None:
        raise ValueError(
            "discrete_linearization: the system has no unique periodic discrete update "
            "(all discrete updates must share one period and offset)"
        )
    period = attr.period_sec()
    if method == "drake":
        is_de, _ = system.IsDifferenceEquationSystem()
        if not is_de:
            raise ValueError(
                f"Linearize needs a difference-equation system; {system.get_name()!r} has "
                f"{context.num_discrete_state_groups()} discrete state groups and "
                f"{context.num_abstract_states()} abstract states (use method='autodiff' or "
                "'simulator_fd')"
            )
        return Linearize(
            system,
            context,
            input_port_index=(
                input_port.get_index() if input_port is not None else InputPortSelection.kNoInput
            ),
            output_port_index=(
                output_port.get_index()
                if output_port is not None
                else OutputPortSelection.kNoOutput
            ),
            equilibrium_check_tolerance=(
                np.inf if equilibrium_check_tolerance is None else equilibrium_check_tolerance
            ),
        )
    if method == "autodiff":
        A, B, C, D, residual = _autodiff_map(system, context, input_port, output_port)
    else:
        A, B, C, D, residual = _simulator_fd_map(system, context, input_port, output_port, h,
                                                 period)
    if equilibrium_check_tolerance is not None and residual > equilibrium_check_tolerance:
        raise RuntimeError(
            f"discrete_linearization: not an equilibrium, |x+ - x| = {residual:g} > "
            f"{equilibrium_check_tolerance:g}"
        )
    return LinearSystem(A, B, C, D, period)


def _input_value(port, context):
    """The double value of a vector input port, or None if it has no value."""
    if port.get_data_type() != PortDataType.kVectorValued or not port.HasValue(context):
        return None
    return np.array(port.Eval(context), dtype=float)


def _autodiff_map(system, context, input_port, output_port):
    if context.num_abstract_states() != 0:
        raise ValueError(
            "method='autodiff' covers discrete updates only; the context has abstract state "
            "(an unrestricted update would be missed): use method='simulator_fd'"
        )
    ad_system = system.ToAutoDiffXd()
    ad_context = ad_system.CreateDefaultContext()
    ad_context.SetTimeStateAndParametersFrom(context)
    sizes = _group_sizes(context)
    x0 = _pack(context.get_discrete_state())
    n = x0.size
    u0 = np.zeros(0) if input_port is None else _input_value(input_port, context)
    if u0 is None:
        raise ValueError(f"input port {input_port.get_name()!r} has no value in the context")
    m = u0.size
    x_ad = InitializeAutoDiff(np.concatenate([x0, u0]))[:, 0]
    _unpack_into(ad_context, x_ad[:n], sizes)
    for i in range(system.num_input_ports()):
        port = system.get_input_port(i)
        ad_port = ad_system.get_input_port(i)
        if input_port is not None and i == input_port.get_index():
            ad_port.FixValue(ad_context, x_ad[n:])
            continue
        value = _input_value(port, context)
        if value is not None:
            ad_port.FixValue(ad_context, value)  # constant (no derivatives)
    x_next = _pack(ad_system.EvalUniquePeriodicDiscreteUpdate(ad_context))
    J = ExtractGradient(x_next).reshape(n, n + m)
    residual = float(np.abs(ExtractValue(x_next).reshape(-1) - x0).max(initial=0.0))
    if output_port is not None:
        y = ad_system.get_output_port(output_port.get_index()).Eval(ad_context)
        Jy = ExtractGradient(np.asarray(y)).reshape(len(y), n + m)
    else:
        Jy = np.zeros((0, n + m))
    return J[:, :n], J[:, n:], Jy[:, :n], Jy[:, n:], residual


def _simulator_fd_map(system, context, input_port, output_port, h, period):
    ctx = context.Clone()
    t0 = context.get_time()
    sizes = _group_sizes(ctx)
    x0 = _pack(ctx.get_discrete_state())
    n = x0.size
    u0 = np.zeros(0) if input_port is None else _input_value(input_port, ctx)
    if u0 is None:
        raise ValueError(f"input port {input_port.get_name()!r} has no value in the context")
    m = u0.size
    simulator = Simulator(system, ctx)
    abstract0 = ctx.get_abstract_state().Clone() if ctx.num_abstract_states() else None

    def set_point(x, u):
        ctx.SetTime(t0)
        _unpack_into(ctx, x, sizes)
        if abstract0 is not None:
            ctx.get_mutable_abstract_state().SetFrom(abstract0)
        if input_port is not None:
            input_port.FixValue(ctx, u)

    def step(x, u):
        set_point(x, u)
        simulator.Initialize()
        simulator.AdvanceTo(t0 + period)
        return _pack(ctx.get_discrete_state())

    def output(x, u):
        set_point(x, u)
        if output_port is None:
            return np.zeros(0)
        return np.array(output_port.Eval(ctx), dtype=float)

    z0 = np.concatenate([x0, u0])
    J = np.zeros((n, n + m))
    Jy = np.zeros((0 if output_port is None else output_port.size(), n + m))
    for j in range(n + m):
        dz = h * max(1.0, abs(z0[j]))
        zp, zm = z0.copy(), z0.copy()
        zp[j] += dz
        zm[j] -= dz
        J[:, j] = (step(zp[:n], zp[n:]) - step(zm[:n], zm[n:])) / (2 * dz)
        Jy[:, j] = (output(zp[:n], zp[n:]) - output(zm[:n], zm[n:])) / (2 * dz)
    residual = float(np.abs(step(x0, u0) - x0).max(initial=0.0))
    return J[:, :n], J[:, n:], Jy[:, :n], Jy[:, n:], residual

"""Stability analysis of the whole simulated robot: the closed loop's one-period map, linearised.

The diagram of the experiments (:func:`slopebal_drake.diagram.build_diagram`: the series-elastic
robot on the board, SAP contact, F/T, IMU and encoders, every controller block including the
COM IK) is linearised about its standing equilibrium, and the loop is analysed with the tools
of :mod:`slopebal_drake.analysis.margins` (python-control margins, eigenvalue and Bode/Nyquist
figures, stability maps).

Why finite differences of a Simulator period. The diagram has eight discrete state groups,
Python blocks that cannot be scalar-converted (the IK, the sensors) and a plant with sampled
output ports, which advances in an *unrestricted* update with abstract state: ``Linearize``
would abort (``SystemExit``) and ``EvalUniquePeriodicDiscreteUpdate`` would return identity rows
for the plant. So the map ``z(k+1) = F(z(k), u(k))`` is one ``Simulator.AdvanceTo(t + T)`` of
the whole diagram from a context whose discrete state is set to ``z(k)``, and its Jacobian is
taken by central differences (:class:`OnePeriodMap`, :func:`linearize_full`).

What the state is.  Every discrete state group of the diagram: the plant's ``[q; v]`` and
the estimator, filter, admittance and IK states.  The plant's sampled output ports (reaction
forces, contact results) live in its abstract state; they are *not* a state of the loop: in a
period the Simulator runs the unrestricted updates (the plant's step, which overwrites them)
before the discrete updates (the controller blocks, the only readers of the F/T), so their
value at the start of a period is never read.  :func:`sampled_state_independence` checks that
numerically (the map is identical with and without re-sampling them at the perturbed state),
and the abstract state is reset to the equilibrium's before every evaluation.  The same event
order makes the controller read the F/T of the step it just took (no extra sample of delay)
while its outputs act one period later; the admittance and the IK each hold their output in
their state, so F/T to motor reference is 2 periods.  The map reproduces that by construction,
and :func:`prediction_check` compares the linear model's prediction with the nonlinear map.

Coordinates.  The pelvis quaternion is replaced by a rotation vector in W (``R = exp(r) R0``),
so that no direction of the state breaks the unit norm.  The fault monitors' flags and counters
and the IK's failure count (counters, eigenvalue 1, read by no block) are removed.  The robot's
horizontal position and yaw on the board are neutral: a continuum of equilibria, three
eigenvalues at 1 (to ~1e-10).  They are weakly coupled to the rest (the board's drives deflect
a little differently when the robot stands elsewhere on it), so they are not deleted but
projected out as a modal subspace (:func:`split_neutral`, :func:`reduce_neutral`); the
slowest remaining modes are friction creep of the feet (time constants 6 to 280 s).

The IK is solved to ``FullRobotSetup.ik_tol`` (1e-12, far below the perturbations' effect on
its targets; :attr:`FullLinearModel.ik_residual` reports the largest residual seen).

Loop break.  With ``build_diagram(..., break_admittance_tau=True)`` the admittance's torque input
is the diagram input ``admittance.tau``: the open loop ``G`` goes from that input to the torque
the resultant measures (``resultant.tau`` at the same tick), and the physical loop is
``u = +y``.  Per axis, the other axis' loop is closed (loop-at-a-time margins), and the margins
are python-control's on the sampled frequency response (:func:`loop_margins`: its
transfer-function route cannot handle ~150 states).

Other inputs, for the predictions checked against simulation: the board's commanded pitch and
pitch rate (the board's desired-state source, whose profile is swapped for the evaluation; see
:func:`_board_command`) and a horizontal force on the pelvis (the plant's
``applied_spatial_force`` input, unconnected in the diagram and fixed here).

Stability maps over ``K_d x B_d`` and added F/T delay reuse one linearisation: the
admittance is a 4-state block whose rows in ``A`` are replaced by Drake's linearisation of a
``DiscreteAdmittance`` with the new gains, fed by the measured Jacobians of its inputs
(:class:`GainSwap`; exact at the linearised gains, and equal to a fresh finite-difference
linearisation of a diagram built with the paper's gains to 1e-9).

Measured at the experiments' gains (``flat_balance``; numbers in ``margins.json`` and notebook
05): closed loop stable, max |z| 0.9999965 (a 280 s creep mode); margins lateral 5.5 dB, delay
22.5 ms, sagittal 8.1 dB (the static crossing, w = 0), 47.2 ms; the paper's printed gains
(eq. 12) give max |z| 2.13 and the simulation, nudged, diverges.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import control
import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.analysis import InitializeParams, Simulator

from slopebal_drake.analysis import margins as mg
from slopebal_drake.analysis.linearization import state_offsets
from slopebal_drake.diagram import (
    TAU_AXES,
    TAU_DELAY,
    AdmittanceStabilityWarning,
    ClosedLoop,
    board_profile_from_scenario,
    build_diagram,
)
from slopebal_drake.robot import model as m
from slopebal_drake.robot.board import AxisProfile, BoardProfile, Sinusoid, evaluate_profile
from slopebal_drake.scenario import (
    ControllerScenario,
    Scenario,
    ScenarioError,
    load_scenario,
    validate,
)
from slopebal_drake.systems.discrete_admittance import DiscreteAdmittance

AXES = TAU_AXES  # ("lateral", "sagittal"), index 0: about B_x, 1: about B_y (design.md)
#: Outputs of :class:`FullLinearModel` (``C``, ``D`` rows): what the controller measures at a
#: tick (F/T resultant, after the plant's step) and state functions at the start of the period.
POST_STEP_OUTPUTS = ("tau_x", "tau_y", "x_cop", "y_cop", "f_z")
STATE_OUTPUTS = ("waist_roll", "waist_pitch", "com_angle_x", "com_angle_y", "board_roll",
                 "board_pitch")
OUTPUT_NAMES = POST_STEP_OUTPUTS + STATE_OUTPUTS
#: Inputs: the admittance's torque (open loop only), the board's commanded pitch [rad] and
#: pitch rate [rad/s], a horizontal force on the pelvis origin in W [N].
INPUT_NAMES = ("tau_x", "tau_y", "board_pitch", "board_pitch_rate", "push_x", "push_y")
#: The robot's horizontal position and yaw in W: a continuum of equilibria (nothing pushes the
#: standing robot back along the board), so three eigenvalues are 1.  They are weakly coupled to
#: the rest (the board's drives deflect under the shifted load), so they are projected out as a
#: modal subspace (:meth:`FullLinearModel.reduced`) rather than deleted.
NEUTRAL_COORDINATES: tuple[str, ...] = ("pelvis_x", "pelvis_y", "pelvis_rz_W")
# Input steps are h times these [N m, rad, rad/s, N].  The pushes' 1e-2 N: at 1e-4 N (a scale of
# 100) the rigid variant's contact solve returns the same iterate, so its push columns came out
# wrong (push_y all zero); from 1e-3 to 1e-1 N they agree to every printed digit, as do the
# series-elastic robot's at 1e-4 and 1e-2 N (measured).
_INPUT_SCALE = {"tau_x": 100.0, "tau_y": 100.0, "board_pitch": 1.0, "board_pitch_rate": 1.0,
                "push_x": 1e4, "push_y": 1e4}


# ---- set-up ----------------------------------------------------------------------------------


#: Range of :attr:`FullRobotSetup.h`, the steps measured to give the same model: at 1e-7 the
#: point-contact solve's tolerance spoils the rigid variant's Jacobian, at 1e-4 the one-period
#: map is no longer linear at the step's scale (see ``h``).
MIN_FD_STEP, MAX_FD_STEP = 1e-6, 1e-5


@dataclass(frozen=True)
class FullRobotSetup:
    """What is linearised, and how.

    Attributes:
        scenario: shipped scenario name or YAML path; ``flat_balance`` is the experiments'
            controller standing on the level board.
        controller: replaces the scenario's ``controller`` section (e.g. :func:`paper_controller`);
            None: the scenario's.
        settings: ``(path, value)`` pairs set on the scenario after ``controller``, as
            ``slopebal run --set`` does (:func:`slopebal_drake.sweep.apply_settings`), e.g.
            ``(("controller.sag_compensation.enabled", 1),)``; empty: none.
        settle_damped_s: first settling phase [s], with the joints' damping raised to
            ``settle_damping`` (the arms' springs ring for seconds otherwise; damping does not
            move the equilibrium); it lasts at least until :data:`BOARD_REST_MARGIN_S` after
            the board stops (:func:`board_still_from`: a ramp to a constant slope).
        settle_s: second phase with the model's damping [s]; with the scenario's
            ``controller.sag_compensation`` on, at least :data:`SAG_SETTLE_TIME_CONSTANTS`
            times its time constant, so that its low-pass has converged.
        settle_damping: joint damping during the first phase [N m s/rad].
        ik_tol: the IK's Newton residual tolerance for the analysis [m, rad].
        ik_max_iterations: its Newton step limit.
        h: finite-difference step for angles [rad], lengths [m] and rates; torques use
            100 h [N m] and the push forces 1e4 h [N] (``_INPUT_SCALE``).  Allowed:
            [:data:`MIN_FD_STEP`, :data:`MAX_FD_STEP`].  Measured
            at ``flat_balance``: max |z|, gain, phase, delay and disk margins agree to 3-4
            digits at 1e-7, 1e-6 and 1e-5; at 1e-4 the one-step check refuses the model (error
            4.7).  On the rigid variant 1e-6 and 1e-5 agree (lateral gain margin 0.338 / 0.341
            dB, delay margin 0.125 / 0.128 ms, a simulation with 1 ms of latency confirming
            it), while at 1e-7 the model has undamped 8-12 Hz modes and a 10.4 ms delay
            margin: the contact solve's tolerance is not far enough below that perturbation.
        log_period: period of the diagram's loggers [s].
        max_one_step_error: largest relative error of the linear model's prediction of one
            period (:func:`prediction_check` at the step ``h``) that :func:`linearize_setting`
            accepts; beyond it the one-period map is not smooth at the scale of the finite
            differences and the linearisation is refused (:class:`LinearizationError`).
    """

    scenario: str = "flat_balance"
    controller: ControllerScenario | None = None
    settings: tuple = ()
    settle_damped_s: float = 1.5
    settle_s: float = 1.0
    settle_damping: float = 30.0
    ik_tol: float = 1e-12
    ik_max_iterations: int = 30
    h: float = 1e-6
    log_period: float = 2e-3
    max_one_step_error: float = 1e-2

    def __post_init__(self):
        object.__setattr__(self, "settings", tuple(tuple(pair) for pair in self.settings))
        for name in ("settle_damped_s", "settle_s"):
            value = getattr(self, name)
            if not 0.0 <= value < math.inf:  # also rejects nan
                raise ValueError(f"FullRobotSetup.{name} = {value!r} must be a time >= 0 s")
        if not MIN_FD_STEP <= self.h <= MAX_FD_STEP:  # also rejects nan
            raise ValueError(f"FullRobotSetup.h = {self.h!r} must be in [{MIN_FD_STEP:g}, "
                             f"{MAX_FD_STEP:g}] (see its docstring for why)")

    def replace(self, **changes) -> FullRobotSetup:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def paper_controller(scenario: str = "flat_balance") -> ControllerScenario:
    """The scenario's controller with the paper's printed admittance: eq. (12) (``compliant``),
    ``K_d = (225, 110)``, ``B_d = (135, 50)``, the identified ``K_s``."""
    c = load_scenario(scenario).controller
    return dataclasses.replace(c, compliant=True, K_d=[225.0, 110.0], B_d=[135.0, 50.0], K_s=None)


#: With spring-sag compensation the second settling phase lasts at least this many of its
#: low-pass time constants.  Not e^-6 of everything: the linear model has a slower mode of the
#: hip pitch's filtered deflection (0.03-0.08 / tau_c), but the start excites it little
#: (measured at tau_c 1 s: hip and ankle filters within 3 % of their 40 s values at 6 s).
SAG_SETTLE_TIME_CONSTANTS = 6.0


def analysis_scenario(setup: FullRobotSetup) -> Scenario:
    """The setup's scenario, with its controller override and settings applied, validated
    (:class:`~slopebal_drake.scenario.ScenarioError` naming a bad setting, or a board that never
    stands still: :func:`board_still_from`)."""
    if any(path == "controller.ik_newton_tol" for path, _value in setup.settings):
        raise ScenarioError(
            "controller.ik_newton_tol: the analysis solves the IK to FullRobotSetup.ik_tol "
            f"({setup.ik_tol:g}) whatever the scenario says, far below the finite differences' "
            "step; leave it out of the settings")
    s = load_scenario(setup.scenario)
    if setup.controller is not None:
        s = dataclasses.replace(s, controller=dataclasses.replace(setup.controller))
    if setup.settings:
        from slopebal_drake.sweep import apply_settings

        s = copy.deepcopy(s)  # the override above shares its lists with the setup's
        apply_settings(s, setup.settings)
    validate(s)
    board_still_from(s)
    return s


#: How long the settling's damped phase lasts at least past the board's last motion [s].
BOARD_REST_MARGIN_S = 1.0


def board_still_from(s: Scenario) -> float:
    """The time [s] from which the scenario's board stands still (``-inf``: it never moves;
    :meth:`~slopebal_drake.robot.board.BoardProfile.still_from`).  The full robot is
    linearised standing on a still board, so a board that never stops (a sinusoid) is a
    :class:`~slopebal_drake.scenario.ScenarioError` naming the axis."""
    t = board_profile_from_scenario(s).still_from()
    if t == math.inf:
        axis = next(a for a in ("roll", "pitch")
                    if any(x.amplitude_deg != 0.0 for x in getattr(s.board, a).sinusoids))
        raise ScenarioError(
            f"board.{axis}.sinusoids: the full robot is linearised standing on a still board, "
            f"and this one never stops (allowed: no sinusoid, or amplitudes of 0; a constant "
            f"slope is board.{axis}.ramp_to_deg)")
    return t


def check_period_is_whole_plant_steps(s: Scenario) -> None:
    """``ValueError`` unless ``controller.period_s`` is a whole number (>= 1) of plant steps
    ``time_step_s``.  The linearisation is of the map over one controller period; with the
    plant stepping out of phase with the controller (e.g. 1.5 ms against 1 ms) that map changes
    from one period to the next and its Jacobian at one of them describes none of the others.
    A simulation runs at such rates (an asynchronous loop); only the analysis refuses them."""
    T, h = s.controller.period_s, s.time_step_s
    n = T / h
    if not (n >= 1.0 - 1e-9 and abs(n - round(n)) <= 1e-9 * max(1.0, n)):
        raise ValueError(
            f"controller.period_s = {T:g} s must be a whole multiple (1, 2, ...) of time_step_s "
            f"= {h:g} s for the one-period linearisation (got {n:g} plant steps per period)")


def _tighten_ik(ik, tol: float, max_iterations: int) -> None:
    """Solve ``ik``'s program to ``tol`` (Newton) from now on (analysis only)."""
    p = ik.params
    changes = {}
    if hasattr(p, "newton_tol"):
        changes.update(newton_tol=tol, newton_max_iterations=max_iterations)
    else:  # SNOPT-only IK
        changes.update(major_feasibility_tol=tol)
    p = dataclasses.replace(p, **changes)
    ik.params = p
    ik.program.params = p


def build_analysis_loop(setup: FullRobotSetup, *, open_loop: bool = False,
                        scenario: Scenario | None = None,
                        admittance_tau_delay: dict[str, int] | None = None) -> ClosedLoop:
    """The experiments' diagram for the analysis: IK tolerance tightened, optionally opened at
    the admittance's torque input (``open_loop``), or closed there through an added delay of
    ``{axis: periods}`` (``admittance_tau_delay``: the simulated counterpart of
    :meth:`GainSwap.closed_loop`'s ``delay``, see :func:`~slopebal_drake.diagram.build_diagram`).
    """
    s = analysis_scenario(setup) if scenario is None else scenario
    check_period_is_whole_plant_steps(s)
    loop = build_diagram(s, log_period=setup.log_period, break_admittance_tau=open_loop,
                         admittance_tau_delay=admittance_tau_delay)
    _tighten_ik(loop.controller.ik, setup.ik_tol, setup.ik_max_iterations)
    return loop


# ---- equilibrium -----------------------------------------------------------------------------


def _pack(context) -> np.ndarray:
    dv = context.get_discrete_state()
    return np.concatenate([dv.get_vector(i).CopyToVector() for i in range(dv.num_groups())])


def _group_sizes(context) -> list[int]:
    return [context.get_discrete_state(i).size()
            for i in range(context.num_discrete_state_groups())]


def _unpack(context, x, sizes) -> None:
    k = 0
    for i, n in enumerate(sizes):
        context.SetDiscreteState(i, x[k:k + n])
        k += n


@dataclass
class Equilibrium:
    """A settled closed-loop state (root context of the closed-loop diagram).

    Attributes:
        context: clone of the root context at ``time``.
        diagram: the diagram it belongs to.
        time: [s].
        max_velocity: largest |generalised velocity| of the plant [rad/s or m/s].
        step_residual: largest |x(k+1) - x(k)| of one period over the plant positions and the
            controller's states (the drift left) [rad, m, N m].
        tau: the measured torque there [N m] (``[x, y]``).
        wall_time_s: settling wall time [s].
        p_cop: the F/T centre of pressure there, ``[x_cop, y_cop]`` in B [m].
        board: the board's commanded ``[roll, pitch]`` there [rad] (still: :func:`settle`
            ends after the board stops; a slope: ``board.pitch.ramp_to_deg``).
    """

    context: object
    diagram: object
    time: float
    max_velocity: float
    step_residual: float
    tau: np.ndarray
    wall_time_s: float
    p_cop: np.ndarray
    board: np.ndarray


def settle(loop: ClosedLoop, setup: FullRobotSetup, *, free_s: float | None = None
           ) -> Equilibrium:
    """Simulate the closed loop until it rests (see :class:`FullRobotSetup`).

    Args:
        loop: the diagram (:func:`build_analysis_loop`).
        setup: the settling phases' lengths and damping.
        free_s: the second phase's length [s], with the model's damping; None:
            ``setup.settle_s``, at least :data:`SAG_SETTLE_TIME_CONSTANTS` sag time constants.
            Given, it is used as is: at an equilibrium whose sway is unstable (a steep slope
            with the sag compensation, ``tools/slope_sway.py``) a long first phase settles
            everything, the sag's low-pass included, and a short second one keeps the sway
            from growing before the linearisation.
    """
    start = time.perf_counter()
    plant, robot = loop.plant, loop.robot_on_board.robot
    simulator = Simulator(loop.diagram)
    ctx = simulator.get_mutable_context()
    simulator.Initialize()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    joints = [plant.GetJointByName(n, robot) for n in m.JOINT_NAMES]
    damping = [j.GetDamping(pc) for j in joints]
    for j in joints:
        j.SetDamping(pc, setup.settle_damping)
    period = loop.scenario.controller.period_s
    damped_s = on_tick(max(setup.settle_damped_s,
                           board_still_from(loop.scenario) + BOARD_REST_MARGIN_S), period)
    simulator.AdvanceTo(damped_s)
    for j, d in zip(joints, damping, strict=True):
        j.SetDamping(pc, d)
    settle_s = setup.settle_s
    sag = loop.scenario.controller.sag_compensation
    if free_s is not None:
        if not free_s >= 0.0:
            raise ValueError(f"settle: free_s must be >= 0 s (got {free_s!r})")
        settle_s = free_s
    elif sag.enabled:
        settle_s = max(settle_s, SAG_SETTLE_TIME_CONSTANTS * sag.time_constant_s)
    t_end = on_tick(damped_s + settle_s, period)
    simulator.AdvanceTo(t_end)
    eq_ctx = ctx.Clone()
    x0 = _pack(ctx)
    simulator.AdvanceTo(next_tick(t_end, period))
    dx = np.abs(_pack(ctx) - x0)
    nq = plant.num_positions()
    nx = plant.num_multibody_states()
    dx[nq:nx] = 0.0  # velocities change by accelerations * T; the residual is about positions
    res = loop.controller.resultant
    res_ctx = res.GetMyContextFromRoot(eq_ctx)
    tau = np.array(res.GetOutputPort("tau").Eval(res_ctx))
    p_cop = np.array(res.GetOutputPort("p_cop").Eval(res_ctx))
    pe = plant.GetMyContextFromRoot(eq_ctx)
    return Equilibrium(
        context=eq_ctx, diagram=loop.diagram, time=t_end,
        max_velocity=float(np.abs(plant.GetVelocities(pe)).max()),
        step_residual=float(dx.max()), tau=tau, wall_time_s=time.perf_counter() - start,
        p_cop=p_cop,
        board=evaluate_profile(board_profile_from_scenario(loop.scenario), t_end)[:2],
    )


def next_tick(t: float, period: float) -> float:
    """The first tick ``k * period`` after ``t`` [s], computed as Drake computes the next time
    of a periodic event (``LeafSystem``'s ``GetNextSampleTime``, offset 0)."""
    k = math.ceil(t / period)
    tick = k * period
    return tick if tick > t else (k + 1) * period


def on_tick(t: float, period: float) -> float:
    """The tick nearest ``t`` [s], as Drake computes it (:func:`next_tick`).

    The one-period map must start on a tick and end on the next one as Drake computes them:
    from one rounding error past a tick (``1.0 + 5.0 + 1.4 + 1.0 + 0.05`` is
    8.450000000000001, not the tick 8.45), a step of ``period`` runs no tick and the map is
    the identity; from some ticks ``t0 + period`` passes the next tick by a rounding error
    and the step runs two (measured on a 1 kHz LeafSystem: 1005 of 5715 ticks ``k * 1e-3``)."""
    return next_tick(t - 0.5 * period, period)


def _copy_state(dst_diagram, dst_ctx, src_diagram, src_ctx) -> None:
    """Time and discrete state, leaf by leaf (by name; leaves the source lacks, e.g. a sensing
    delay, keep their defaults until the destination's initialization events fill them).  The
    abstract state (sampled ports, with geometry ids of the source's SceneGraph) is not copied:
    re-sample it with the destination's initialization events."""
    dst_ctx.SetTime(src_ctx.get_time())
    src = {n: (o, k) for n, o, k in _leaves_with_state(src_diagram, src_ctx)}
    x_src = _pack(src_ctx)
    for name, _o, size in _leaves_with_state(dst_diagram, dst_ctx):
        if name not in src:
            _fill_sensor_delay(dst_diagram, dst_ctx, name, src_diagram, src_ctx)
            continue
        o, k = src[name]
        if k != size:
            raise ValueError(f"state of {name!r} differs in size ({k} vs {size})")
        sub = dst_diagram
        for part in name.split("/"):
            sub = sub.GetSubsystemByName(part)
        sctx = sub.GetMyMutableContextFromRoot(dst_ctx)
        _unpack(sctx, x_src[o:o + k], _group_sizes(sctx))


# ---- the one-period map ----------------------------------------------------------------------


def _quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def _quat_exp(r):
    angle = float(np.linalg.norm(r))
    if angle < 1e-300:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * np.asarray(r) / angle])


def _quat_log(q):
    q = np.asarray(q) / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-300:
        return np.zeros(3)
    return 2.0 * math.atan2(s, q[0]) * q[1:] / s


@contextlib.contextmanager
def _board_command(source, profile0: BoardProfile, t0: float, pitch: float, pitch_rate: float):
    """Temporarily command ``pitch`` [rad] and ``pitch_rate`` [rad/s] on top of the board's
    profile at time ``t0`` (analysis only: the source's profile is swapped and restored)."""
    base = evaluate_profile(profile0, t0)
    if pitch == 0.0 and pitch_rate == 0.0:
        yield
        return
    w = 2.0 * math.pi
    pitch_axis = AxisProfile(offset=float(base[1] + pitch),
                             sinusoids=(Sinusoid(pitch_rate / w + base[3] / w, 1.0, -w * t0),))
    roll_axis = AxisProfile(offset=float(base[0]),
                            sinusoids=(Sinusoid(base[2] / w, 1.0, -w * t0),))
    source._profile = BoardProfile(roll_axis, pitch_axis, start=0.0, ramp_in=0.0)
    try:
        yield
    finally:
        source._profile = profile0


def _fill_sensor_delay(dst_diagram, dst_ctx, name, src_diagram, src_ctx) -> None:
    """Fill a :class:`~slopebal_drake.systems.sensor_delay.SensorDelay` with what it would hold
    at the source's equilibrium: a sensing latency (``sensors.latency_s``) with the readings
    the source's controller receives, an added delay on the admittance's torque
    (``admittance_tau_delay``) with that axis' F/T torque (its own initialization event would
    fill it with the plant's not-yet-sampled F/T, zeros)."""
    from slopebal_drake.systems.sensor_delay import SensorDelay

    delay = dst_diagram.GetSubsystemByName(name) if "/" not in name else None
    if not isinstance(delay, SensorDelay):
        return
    ctrl = src_diagram.GetSubsystemByName("controller")
    cctx = ctrl.GetMyContextFromRoot(src_ctx)
    if name.startswith(TAU_DELAY + "_"):
        tau = ctrl.GetOutputPort("resultant.tau").Eval(cctx)
        readings = [tau[TAU_AXES.index(name[len(TAU_DELAY) + 1:])]]
    else:
        readings = [ctrl.GetInputPort(delay.get_input_port(g).get_name()).Eval(cctx)
                    for g in range(delay.num_input_ports())]
    delay.fill(delay.GetMyMutableContextFromRoot(dst_ctx), readings)


def _leaves_with_state(diagram, context, prefix=""):
    """``(name, offset, size)`` of every leaf with discrete state, in the packed order."""
    out = []
    offsets = state_offsets(diagram, context)
    for name, start in offsets.items():
        sub = diagram
        for part in name.split("/"):
            sub = sub.GetSubsystemByName(part)
        size = sum(g.size() for g in _groups(sub.GetMyContextFromRoot(context)))
        if size:
            out.append((name, start, size))
    return sorted(out, key=lambda t: t[1])


def _groups(ctx):
    return [ctx.get_discrete_state(i) for i in range(ctx.num_discrete_state_groups())]


class OnePeriodMap:
    """One period of the whole diagram, ``(z, u) -> (z+, y)``, as the Simulator runs it.

    ``z`` are the minimal coordinates of all discrete state (the pelvis quaternion replaced by a
    rotation vector in W, see the module docstring); ``u`` a dict of inputs (names in
    :data:`INPUT_NAMES`; absent = the equilibrium's); ``y`` the F/T quantities the controller
    read at that tick (:data:`POST_STEP_OUTPUTS`).

    Args:
        loop: a diagram from :func:`build_analysis_loop` (closed or opened at ``tau``).
        equilibrium: the operating point (from :func:`settle` on a diagram of the same
            structure).
    """

    def __init__(self, loop: ClosedLoop, equilibrium: Equilibrium):
        self.loop = loop
        self.diagram = diagram = loop.diagram
        self.plant = plant = loop.plant
        self.period = loop.scenario.controller.period_s
        self.ctx = diagram.CreateDefaultContext()
        _copy_state(diagram, self.ctx, equilibrium.diagram, equilibrium.context)
        self.t0 = equilibrium.time
        if on_tick(self.t0, self.period) != self.t0 or on_tick(
                self.t0, plant.time_step()) != self.t0:
            raise ValueError(
                f"OnePeriodMap: the equilibrium's time {self.t0!r} s is not on the tick grid "
                f"(k * {self.period:g} s and k * {plant.time_step():g} s, as Drake computes "
                f"event times: {on_tick(self.t0, self.period)!r}), so one period would run "
                f"no tick; settle() ends on a tick")
        self._t1 = next_tick(self.t0, self.period)  # the step's end, the next tick
        self.sizes = _group_sizes(self.ctx)
        self.x0 = _pack(self.ctx)
        self.simulator = Simulator(diagram, self.ctx)
        self.plant_ctx = plant.GetMyMutableContextFromRoot(self.ctx)
        robot = loop.robot_on_board.robot
        self._pelvis = plant.GetBodyByName(m.PELVIS_BODY, robot)
        self._feet = [plant.GetBodyByName(n, robot) for n in m.FOOT_BODIES]
        self._robot = robot
        self._push_port = plant.get_applied_spatial_force_input_port()
        self._push_port.FixValue(self.plant_ctx, [])
        self.open_loop = diagram.HasInputPort("admittance.tau")
        self.tau0 = np.array(equilibrium.tau)
        if self.open_loop:
            self._tau_port = diagram.GetInputPort("admittance.tau")
            self._tau_port.FixValue(self.ctx, self.tau0)
        self._board = loop.robot_on_board.board_source
        self._profile0 = self._board.profile
        # No initialization events: the plant's sampled ports are not read before its step
        # overwrites them (sampled_state_independence), and a SensorDelay is filled already.
        self.simulator.Initialize(InitializeParams(suppress_initialization_events=True))
        self.abstract0 = self.ctx.get_abstract_state().Clone()
        # coordinates
        offsets = state_offsets(diagram, self.ctx)
        self.offsets = offsets
        ip = offsets[plant.get_name()]
        self._iq = ip + self._pelvis.floating_positions_start()  # qw in x
        self._quat0 = self.x0[self._iq:self._iq + 4].copy()
        self.z0 = self.to_z(self.x0)
        self.state_names = self._names()
        self.ik_residuals: list[float] = []
        self.evaluations = 0

    # -- coordinates --
    def _names(self) -> list[str]:
        plant = self.plant
        names = []
        for i, name in enumerate(plant.GetStateNames(False)):
            if i == self._iq - self.offsets[plant.get_name()]:
                names += ["pelvis_rx_W", "pelvis_ry_W", "pelvis_rz_W"]
            elif self._iq < i + self.offsets[plant.get_name()] < self._iq + 4:
                continue
            else:
                names.append(name)
        for leaf, _start, size in _leaves_with_state(self.diagram, self.ctx):
            if leaf == plant.get_name():
                continue
            names += [f"{leaf}[{j}]" for j in range(size)]
        return names

    def to_z(self, x) -> np.ndarray:
        """Minimal coordinates of a packed discrete state."""
        i = self._iq
        q = x[i:i + 4]
        r = _quat_log(_quat_mul(q, self._quat0 * np.array([1, -1, -1, -1])))
        return np.concatenate([x[:i], r, x[i + 4:]])

    def to_x(self, z) -> np.ndarray:
        """Packed discrete state of minimal coordinates ``z``."""
        i = self._iq
        q = _quat_mul(_quat_exp(z[i:i + 3]), self._quat0)
        return np.concatenate([z[:i], q, z[i + 3:]])

    # -- evaluation --
    def set_state(self, z) -> None:
        """Put ``z`` into the work context (time ``t0``, abstract state of the equilibrium)."""
        self.ctx.SetTime(self.t0)
        _unpack(self.ctx, self.to_x(z), self.sizes)
        self.ctx.get_mutable_abstract_state().SetFrom(self.abstract0)

    def step(self, z, u: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(z+, y)``: one period from ``z`` with inputs ``u`` (deviations from equilibrium)."""
        u = {} if u is None else u
        self.set_state(z)
        if self.open_loop:
            self._tau_port.FixValue(self.ctx, self.tau0 + np.array(
                [u.get("tau_x", 0.0), u.get("tau_y", 0.0)]))
        elif "tau_x" in u or "tau_y" in u:
            raise ValueError("the tau input needs a diagram opened at the admittance's tau")
        push = [u.get("push_x", 0.0), u.get("push_y", 0.0)]
        if push[0] or push[1]:
            f = ExternallyAppliedSpatialForce()
            f.body_index = self._pelvis.index()
            f.p_BoBq_B = np.zeros(3)
            f.F_Bq_W = SpatialForce(np.zeros(3), np.array([push[0], push[1], 0.0]))
            self._push_port.FixValue(self.plant_ctx, [f])
        else:
            self._push_port.FixValue(self.plant_ctx, [])
        with _board_command(self._board, self._profile0, self.t0, u.get("board_pitch", 0.0),
                            u.get("board_pitch_rate", 0.0)):
            self.ctx.SetTime(self.t0)
            self.simulator.Initialize(InitializeParams(suppress_initialization_events=True))
            self.simulator.AdvanceTo(self._t1)
        self.evaluations += 1
        last = self.loop.controller.ik.last_result
        if last is not None:
            self.ik_residuals.append(max(last.com_error, last.foot_position_error,
                                         last.foot_angle_error))
        return self.to_z(_pack(self.ctx)), self.post_step_outputs()

    def contact_points(self) -> tuple[int, float]:
        """``(count, smallest penetration depth [m])`` of the contacts the plant's last step
        used (work context after a step); on hydroelastic contact the count is of contact
        surfaces and the depth NaN."""
        results = self.plant.get_contact_results_output_port().Eval(self.plant_ctx)
        depths = [results.point_pair_contact_info(i).point_pair().depth
                  for i in range(results.num_point_pair_contacts())]
        return (len(depths) + results.num_hydroelastic_contacts(),
                min(depths, default=math.nan))

    def post_step_outputs(self) -> np.ndarray:
        """The F/T quantities the controller read at the last tick (work context after a step)."""
        c = self.loop.controller.diagram.GetMyContextFromRoot(self.ctx)
        ctrl = self.loop.controller.diagram
        tau = ctrl.GetOutputPort("resultant.tau").Eval(c)
        cop = ctrl.GetOutputPort("resultant.p_cop").Eval(c)
        fz = ctrl.GetOutputPort("resultant.f_z").Eval(c)
        return np.array([tau[0], tau[1], cop[0], cop[1], fz[0]])

    def admittance_inputs(self, z) -> np.ndarray:
        """``[q0 (2), q0_dot (2), alpha (2)]`` the admittance reads at the tick from ``z``: the
        compensator's and the filter's outputs, functions of the filter's state (the plant's
        step does not change them)."""
        self.set_state(z)
        c = self.loop.controller.diagram.GetMyContextFromRoot(self.ctx)
        ctrl = self.loop.controller.diagram
        return np.concatenate([ctrl.GetOutputPort(n).Eval(c) for n in
                               ("compensator.q0", "compensator.q0_dot", "filter.alpha_filter")])

    def state_outputs(self, z) -> np.ndarray:
        """:data:`STATE_OUTPUTS` as functions of the state ``z``."""
        self.set_state(z)
        return state_functions(self.plant, self.plant_ctx, self._robot)


def state_functions(plant, plant_ctx, robot) -> np.ndarray:
    """Waist (pelvis) roll and pitch in W, COM angles in B (``[x, y]``, design.md signs) and
    the board's roll and pitch [rad], from the plant's state."""
    X_WP = plant.EvalBodyPoseInWorld(plant_ctx, plant.GetBodyByName(m.PELVIS_BODY, robot))
    rpy = RollPitchYaw(X_WP.rotation()).vector()
    X_WB = m.base_frame_from_feet(
        *[plant.EvalBodyPoseInWorld(plant_ctx, plant.GetBodyByName(n, robot))
          for n in m.FOOT_BODIES])
    com_B = X_WB.inverse().multiply(plant.CalcCenterOfMassPositionInWorld(plant_ctx, [robot]))
    theta_x = math.atan2(-com_B[1], com_B[2])
    theta_y = math.atan2(com_B[0], com_B[2])
    roll = plant.GetJointByName("board_roll").get_angle(plant_ctx)
    pitch = plant.GetJointByName("board_pitch").get_angle(plant_ctx)
    return np.array([rpy[0], rpy[1], theta_x, theta_y, roll, pitch])


# ---- linearisation ---------------------------------------------------------------------------


@dataclass
class FullLinearModel:
    """``z+ = A z + B u``, ``y = C z + D u`` of the whole diagram about an equilibrium.

    Attributes:
        A, B, C, D: matrices; ``dt``: the period [s].
        state_names: the kept coordinates (see the module docstring).
        input_names: subset of :data:`INPUT_NAMES`.
        output_names: :data:`OUTPUT_NAMES`.
        removed: names of the removed (neutral or counter) coordinates.
        removed_coupling: largest |entry| by which a kept state or output depends on a removed
            coordinate (0 up to finite-difference noise: they are truly neutral).
        open_loop: True if the loop is broken at the admittance's ``tau``.
        ik_residual: largest IK residual (COM [m], feet [m, rad]) over the evaluations.
        h: the finite-difference step.
        evaluations: one-period maps evaluated; wall_time_s: their wall time [s].
        operating_point: ``z0`` (all coordinates, before removal) and the map.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    state_names: list[str]
    input_names: list[str]
    output_names: list[str]
    removed: list[str]
    removed_coupling: float
    removed_coupling_by_name: dict
    open_loop: bool
    ik_residual: float
    h: float
    evaluations: int
    wall_time_s: float
    keep: np.ndarray = field(repr=False, default=None)
    map: OnePeriodMap | None = field(repr=False, default=None)
    admittance_inputs: dict = field(repr=False, default_factory=dict)

    def index(self, name: str) -> int:
        """Position of a state in ``A``."""
        return self.state_names.index(name)

    def input_index(self, name: str) -> int:
        return self.input_names.index(name)

    def output_index(self, name: str) -> int:
        return self.output_names.index(name)

    def closed_loop(self) -> FullLinearModel:
        """The loop closed at the admittance's ``tau`` (``u_tau = y_tau``), other inputs kept."""
        if not self.open_loop:
            return self
        it = [self.input_index("tau_x"), self.input_index("tau_y")]
        yt = [self.output_index("tau_x"), self.output_index("tau_y")]
        if np.abs(self.D[np.ix_(yt, it)]).max() > 1e-9:
            raise RuntimeError("the measured tau depends directly on the admittance's input")
        rest = [j for j in range(len(self.input_names)) if j not in it]
        Bt, Ct, Dt = self.B[:, it], self.C[yt], self.D[yt]
        A = self.A + Bt @ Ct
        B = self.B[:, rest] + Bt @ Dt[:, rest]
        C = self.C + self.D[:, it] @ Ct
        D = self.D[:, rest] + self.D[:, it] @ Dt[:, rest]
        return dataclasses.replace(self, A=A, B=B, C=C, D=D,
                                   input_names=[self.input_names[j] for j in rest],
                                   open_loop=False)

    def eigenvalues(self, *, neutral: bool = False) -> np.ndarray:
        """Eigenvalues of ``A``; without the three neutral ones unless ``neutral``."""
        ev = np.linalg.eigvals(self.A)
        if neutral:
            return ev
        return split_neutral(self.A, self.state_names)[0]

    def neutral_eigenvalues(self) -> np.ndarray:
        """The three eigenvalues of the neutral modes (1 up to finite-difference noise)."""
        return split_neutral(self.A, self.state_names)[1]

    def max_abs_eig(self) -> float:
        """Largest ``|z|`` without the neutral modes."""
        return float(np.abs(self.eigenvalues()).max())

    def reduced(self) -> ReducedModel:
        """The model with the neutral modal subspace projected out (see :func:`reduce_neutral`)."""
        return reduce_neutral(self)

    def state_space(self, inputs, outputs) -> control.StateSpace:
        """python-control ``StateSpace`` from the named inputs to the named outputs."""
        iu = [self.input_index(n) for n in inputs]
        iy = [self.output_index(n) for n in outputs]
        return control.ss(self.A, self.B[:, iu], self.C[iy], self.D[np.ix_(iy, iu)], self.dt)


def _neutral_indices(names) -> list[int]:
    return [names.index(n) for n in NEUTRAL_COORDINATES if n in names]


class NeutralModeError(RuntimeError):
    """The linear model's neutral eigenvalues (:data:`NEUTRAL_COORDINATES`) cannot be told
    apart from its other modes (:func:`split_neutral`)."""


def split_neutral(A: np.ndarray, names, tol: float = 1e-5):
    """``(eigenvalues, neutral eigenvalues)`` of ``A``: the neutral ones are the
    ``len(NEUTRAL_COORDINATES)`` eigenvalues closest to 1 (within ``tol``) among those whose
    eigenvectors lean on the neutral coordinates (the robot's horizontal position and yaw: an
    entry at least 0.2 of the largest).  They are 1 to ~1e-9 at a well-settled equilibrium; two
    of them form a nearly defective pair, which a less settled state splits to ~1e-7.

    The eigenvectors are compared in the finite differences' units (each entry divided by its
    coordinate's :func:`_fd_scale`: 1e-6 rad weighs as much as 1e-4 N m of the admittance's
    torque memory).  In raw units a coupling of the yaw into that memory decides, and that
    column is not smooth at the 1e-6 step: on the rigid variant a yaw perturbation below about
    4e-6 rad leaves the plant's velocities after one step bit-identical (the contact solve,
    warm-started at the equilibrium, returns the same answer) and moves the torque memory by
    -0.10 N m/rad, above about 6e-6 rad the velocities move by ~1e-8 and the memory by -0.56
    N m/rad with a jump of 4e-6 N m between.  On Python 3.13 with drake 1.58 one side of the
    central difference fell beyond that kink (-7.6 N m/rad), the yaw mode's eigenvector became
    mostly torque, and its raw weight was 0.04.

    Raises:
        NeutralModeError: if fewer such eigenvalues are found.
    """
    ev, V = np.linalg.eig(A)
    idx = _neutral_indices(names)
    if not idx:
        return ev, np.zeros(0, complex)
    V = V / np.array([_fd_scale(n) for n in names])[:, None]
    weight = np.abs(V[idx]).max(axis=0) / np.abs(V).max(axis=0)
    near = np.flatnonzero((np.abs(ev - 1.0) < tol) & (weight > 0.2))
    chosen = near[np.argsort(np.abs(ev[near] - 1.0))][: len(idx)]
    if len(chosen) < len(idx):
        raise NeutralModeError(
            f"split_neutral: expected {len(idx)} neutral eigenvalues at 1 (the robot's "
            f"horizontal position and yaw), found {len(chosen)} within {tol:g} (weights "
            f"{np.round(weight[chosen], 3).tolist()}): another slow mode is mixed with them, "
            f"e.g. an equilibrium not yet at rest (settle longer: FullRobotSetup.settle_s)"
        )
    rest = np.setdiff1d(np.arange(ev.size), chosen)
    return ev[rest], ev[chosen]


@dataclass
class ReducedModel:
    """A :class:`FullLinearModel` without its neutral modes: ``A = U^T A_full U`` on an
    orthonormal basis ``U`` of the complementary invariant subspace; ``B = U^T P B_full``
    with ``P`` the projector along the neutral subspace; ``C = C_full U``.

    Attributes:
        invariance_residual: ``|A_full U - U A| / |A_full|`` (0 up to noise: ``U`` is invariant).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    input_names: list[str]
    output_names: list[str]
    U: np.ndarray
    P: np.ndarray
    invariance_residual: float

    def state_space(self, inputs, outputs) -> control.StateSpace:
        iu = [self.input_names.index(n) for n in inputs]
        iy = [self.output_names.index(n) for n in outputs]
        return control.ss(self.A, self.B[:, iu], self.C[iy], self.D[np.ix_(iy, iu)], self.dt)

    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def max_abs_eig(self) -> float:
        return float(np.abs(self.eigenvalues()).max())


def _real_basis(vectors: np.ndarray) -> np.ndarray:
    """Orthonormal real basis of the span of complex ``vectors`` (columns), closed under
    conjugation."""
    M = np.hstack([vectors.real, vectors.imag])
    u, sv, _ = np.linalg.svd(M, full_matrices=False)
    return u[:, sv > 1e-9 * sv[0]][:, : vectors.shape[1]]


def reduce_neutral(model: FullLinearModel, tol: float = 1e-5) -> ReducedModel:
    """Project the neutral modes (see :func:`split_neutral`) out of ``model``."""
    import scipy.linalg

    A = model.A
    ev, VL, VR = scipy.linalg.eig(A, left=True, right=True)
    _rest, neutral = split_neutral(A, model.state_names, tol)
    chosen: list[int] = []  # scipy's indices of the neutral values, each taken once (two of
    for z in neutral:       # them are a nearly defective pair, equal to ~1e-9)
        distance = np.abs(ev - z)
        distance[chosen] = np.inf
        chosen.append(int(np.argmin(distance)))
    V = _real_basis(VR[:, chosen])
    W = _real_basis(VL[:, chosen])
    U = scipy.linalg.null_space(W.T)
    P = np.eye(A.shape[0]) - V @ np.linalg.solve(W.T @ V, W.T)
    Ar = U.T @ A @ U
    residual = float(np.abs(A @ U - U @ Ar).max() / np.abs(A).max())
    return ReducedModel(A=Ar, B=U.T @ P @ model.B, C=model.C @ U, D=model.D, dt=model.dt,
                        input_names=list(model.input_names),
                        output_names=list(model.output_names), U=U, P=P,
                        invariance_residual=residual)


def _fd_scale(name: str) -> float:
    """Finite-difference scale of a coordinate: 100 for torques (the admittance's tau(i-1), and
    an added F/T delay's states in :class:`GainSwap`)."""
    if name.startswith("controller/admittance[") and name[-2] in "23" and name[-3] == "[":
        return 100.0
    if name.startswith("delay_"):
        return 100.0
    return 1.0


def _removed_coordinates(pmap: OnePeriodMap) -> list[int]:
    """Counter coordinates (fault monitors' flags and counts, the IK's failure count, a
    sensing delay's refill flag)."""
    out = []
    ctx = pmap.ctx
    # fault-monitor groups: every discrete group after the first of each controller block
    for name, start in pmap.offsets.items():
        if not name.startswith("controller/"):
            continue
        sub = pmap.loop.diagram.GetSubsystemByName("controller").GetSubsystemByName(
            name.split("/", 1)[1])
        sctx = sub.GetMyContextFromRoot(ctx)
        k = start - 1  # z index = x index - 1 after the quaternion (controller states follow)
        for g in range(sctx.num_discrete_state_groups()):
            size = sctx.get_discrete_state(g).size()
            if g >= 1:
                out += list(range(k, k + size))
            k += size
    # a sensing delay's refill flag and initial time (its last group), constants once filled
    from slopebal_drake.systems.sensor_delay import SensorDelay

    for name, start in pmap.offsets.items():
        sub = pmap.loop.diagram.GetSubsystemByName(name) if "/" not in name else None
        if isinstance(sub, SensorDelay):
            sctx = sub.GetMyContextFromRoot(ctx)
            k = start - (start > pmap._iq) + sum(sctx.get_discrete_state(g).size()
                                for g in range(sctx.num_discrete_state_groups() - 1))
            out += [k, k + 1]
    ik = pmap.loop.controller.ik
    ik_start = pmap.offsets["controller/ik"] - 1
    out.append(ik_start + ik.program.num_positions + m.NUM_JOINTS)  # failures count
    return sorted(set(out))


def linearize_full(
    loop: ClosedLoop,
    equilibrium: Equilibrium,
    *,
    h: float = 1e-6,
    inputs: tuple[str, ...] | None = None,
) -> FullLinearModel:
    """Central-difference Jacobian of the one-period map of ``loop`` at ``equilibrium``.

    Args:
        loop: closed, or opened at ``tau`` (then ``tau_x``, ``tau_y`` are inputs).
        equilibrium: from :func:`settle`.
        h: step (see :class:`FullRobotSetup`).
        inputs: input names; default all that apply to ``loop``.

    Returns:
        :class:`FullLinearModel` with the neutral and counter coordinates removed.
    """
    start = time.perf_counter()
    pmap = OnePeriodMap(loop, equilibrium)
    if inputs is None:
        inputs = tuple(n for n in INPUT_NAMES if pmap.open_loop or not n.startswith("tau"))
    z0 = pmap.z0
    n, mu = z0.size, len(inputs)
    ny_post = len(POST_STEP_OUTPUTS)
    J = np.zeros((n, n + mu))
    Jy = np.zeros((ny_post, n + mu))
    for j in range(n + mu):
        if j < n:
            dz = h * _fd_scale(pmap.state_names[j])
            zp, zm = z0.copy(), z0.copy()
            zp[j] += dz
            zm[j] -= dz
            (fp, yp), (fm, ym) = pmap.step(zp), pmap.step(zm)
        else:
            name = inputs[j - n]
            dz = h * _INPUT_SCALE[name]
            (fp, yp), (fm, ym) = pmap.step(z0, {name: dz}), pmap.step(z0, {name: -dz})
        J[:, j] = (fp - fm) / (2 * dz)
        Jy[:, j] = (yp - ym) / (2 * dz)
    # state functions and the admittance's other inputs (no step needed)
    ns = len(STATE_OUTPUTS)
    Cs = np.zeros((ns, n))
    Ca = np.zeros((6, n))
    for j in range(n):
        dz = h * _fd_scale(pmap.state_names[j])
        zp, zm = z0.copy(), z0.copy()
        zp[j] += dz
        zm[j] -= dz
        Cs[:, j] = (pmap.state_outputs(zp) - pmap.state_outputs(zm)) / (2 * dz)
        Ca[:, j] = (pmap.admittance_inputs(zp) - pmap.admittance_inputs(zm)) / (2 * dz)
    adm_inputs = {"C": Ca, "value": pmap.admittance_inputs(z0)}
    pmap.set_state(z0)
    removed = _removed_coordinates(pmap)
    keep = np.setdiff1d(np.arange(n), removed)
    A = J[:, :n]
    C = np.vstack([Jy[:, :n], Cs])
    D = np.vstack([Jy[:, n:], np.zeros((ns, mu))])
    B = J[:, n:]
    coupling_by_name = {
        pmap.state_names[r]: float(max(np.abs(A[keep, r]).max(), np.abs(C[:, r]).max()))
        for r in removed
    }
    coupling = max(coupling_by_name.values(), default=0.0)
    return FullLinearModel(
        A=A[np.ix_(keep, keep)], B=B[keep], C=C[:, keep], D=D, dt=pmap.period,
        state_names=[pmap.state_names[i] for i in keep], input_names=list(inputs),
        output_names=list(OUTPUT_NAMES), removed=[pmap.state_names[i] for i in removed],
        removed_coupling=float(coupling), removed_coupling_by_name=coupling_by_name,
        open_loop=pmap.open_loop,
        ik_residual=float(max(pmap.ik_residuals, default=math.nan)), h=h,
        evaluations=pmap.evaluations, wall_time_s=time.perf_counter() - start, keep=keep,
        map=pmap, admittance_inputs={"C": Ca[:, keep], "value": adm_inputs["value"],
                                     "params": loop.controller.admittance.params,
                                     "state": pmap.x0[_admittance_slice(pmap)].copy()},
    )


def _admittance_slice(pmap: OnePeriodMap) -> slice:
    i = pmap.offsets["controller/admittance"]
    return slice(i, i + 4)


# ---- the analysis at one setting -------------------------------------------------------------


class LinearizationError(ValueError):
    """The finite-difference linear model does not predict the diagram's one-period map."""


@dataclass
class FullRobotLinearization:
    """Closed- and open-loop linearisations at one controller setting.

    Attributes:
        setup: the :class:`FullRobotSetup`.
        equilibrium: the settled state.
        closed: finite differences of the closed-loop diagram (inputs: board, push).
        open: of the diagram opened at the admittance's ``tau`` (inputs: tau), or None.
        closure_mismatch: ``|A_closed - (A_open + B_tau C_tau)| / |A_closed|``: the two
            diagrams agree on the loop (0 up to finite-difference noise).
    """

    setup: FullRobotSetup
    equilibrium: Equilibrium
    closed: FullLinearModel
    open: FullLinearModel | None
    closure_mismatch: float
    loops: dict = field(default_factory=dict)


def linearize_setting(setup: FullRobotSetup = FullRobotSetup(), *, open_loop: bool = True,
                      equilibrium: Equilibrium | None = None) -> FullRobotLinearization:
    """Build, settle and linearise the closed loop (and the loop opened at ``tau``).

    Args:
        setup: what to linearise.
        open_loop: also linearise the opened diagram (for the loop transfers and margins).
        equilibrium: reuse a settled state (of a diagram of the same structure) instead of
            settling; e.g. a destabilising setting linearised at the default's equilibrium.
    """
    loop = build_analysis_loop(setup)
    eq = settle(loop, setup) if equilibrium is None else equilibrium
    closed = linearize_full(loop, eq, h=setup.h)
    _check_one_step(closed, setup, loop.scenario.contact)
    opened = None
    mismatch = math.nan
    if open_loop:
        oloop = build_analysis_loop(setup, open_loop=True)
        opened = linearize_full(oloop, eq, h=setup.h, inputs=("tau_x", "tau_y"))
        mismatch = closure_mismatch(closed, opened)
        warn_if_loops_disagree(mismatch)
    return FullRobotLinearization(setup=setup, equilibrium=eq, closed=closed, open=opened,
                                  closure_mismatch=mismatch)


#: :func:`warn_if_loops_disagree`'s bound on :func:`closure_mismatch` (measured: 9.2e-7 at
#: ``flat_balance``; 3.1e-7 at the very still equilibrium of a 4 s sag filter, where both
#: diagrams hold the same spurious arm modes, which :func:`slow_mode_check` catches instead).
CLOSURE_TOLERANCE = 1e-4


def closure_mismatch(closed: FullLinearModel, opened: FullLinearModel) -> float:
    """``max |A_closed - (A_open + B_tau C_tau)| / max |A_closed|``: how far the loop opened at
    the admittance's ``tau``, closed again by hand, is from the closed diagram's own
    linearisation (0 up to finite-difference noise when the opened diagram is the closed one
    cut at that input and nowhere else)."""
    return float(np.abs(opened.closed_loop().A - closed.A).max() / np.abs(closed.A).max())


def warn_if_loops_disagree(mismatch: float) -> None:
    """One :class:`LinearizationWarning` line if ``mismatch`` (:func:`closure_mismatch`)
    exceeds :data:`CLOSURE_TOLERANCE`: the loop transfers and margins come from the opened
    loop, so they would then describe another loop than the one simulated."""
    if not mismatch > CLOSURE_TOLERANCE:  # nan (no opened loop) passes
        return
    warnings.warn(LinearizationWarning(
        f"full robot: the loop opened at the admittance's tau and closed again differs from "
        f"the closed loop's own linearisation by {mismatch:.2g} (largest entry of A, relative; "
        f"allowed {CLOSURE_TOLERANCE:g}), so the loop transfers and margins, which come from "
        f"the opened loop, are not to be trusted: the opened diagram must be the closed one "
        f"with the admittance's tau input cut and nothing else changed"), stacklevel=3)


def _check_one_step(closed: FullLinearModel, setup: FullRobotSetup, contact: str) -> None:
    """Refuse a linearisation that does not predict one period of its own map (measured: point
    contact 5.5e-6; hydroelastic 0.10-0.14 at steps of 1e-6 and 1e-5, its contact surfaces
    changing shape between the perturbed evaluations)."""
    check = prediction_check(closed, steps=1, scale=setup.h)
    if not check["one_step"] <= setup.max_one_step_error:
        raise LinearizationError(one_step_refusal(check, setup, contact))


def one_step_refusal(check: dict, setup: FullRobotSetup, contact: str) -> str:
    """The one-line message of :func:`linearize_setting`'s refusal, from a
    :func:`prediction_check`: the error, the coordinate where it is largest, and why the map is
    not smooth when that can be told: a contact that opens or closes within the perturbation
    (on an 18 deg slope a 1e-5 step lifts two toe corners resting 22 um deep, see
    docs/stability.md)."""
    worst = check["worst"]
    where = (f"; largest at {worst['state']} (nonlinear {worst['nonlinear']:.3g}, "
             f"linear {worst['linear']:.3g})")
    c = check["contacts"]
    if contact == "hydroelastic":
        why = "; hydroelastic contact is not smooth at this scale, linearise on point contact"
    elif c["perturbed"] != c["equilibrium"]:
        smaller = (f"take a smaller FullRobotSetup.h (allowed {MIN_FD_STEP:g} to "
                   f"{MAX_FD_STEP:g})" if check["scale"] > MIN_FD_STEP else
                   "the equilibrium is at a contact switch")
        why = (f"; the perturbed period had {c['perturbed']} contact points, the equilibrium's "
               f"{c['equilibrium']} (the shallowest {c['min_depth_m']:.2g} m deep): a contact "
               f"opens or closes within the perturbation, {smaller}")
    else:
        why = ""
    return (f"the linear model of {setup.scenario!r} does not predict its one-period map: "
            f"relative one-step error {check['one_step']:.2g} for a {check['scale']:g} "
            f"perturbation, "
            f"FullRobotSetup.max_one_step_error = {setup.max_one_step_error:g}{where}{why}")


def axis_loop_transfer(opened: FullLinearModel | ReducedModel, axis: str) -> control.StateSpace:
    """Loop transfer ``L`` (python-control's negative-feedback form) of one axis, broken at the
    admittance's torque input, the other axis' loop closed.

    ``G`` goes from the admittance's ``tau`` input to the measured ``tau`` (same axis); the
    physical loop is ``u = +y``, so ``L = -G`` (:func:`~slopebal_drake.analysis.margins.
    loop_transfer` with ``feedback_sign=+1``).
    """
    a = AXES.index(axis)
    o = 1 - a
    names = ("tau_x", "tau_y")
    G = opened.state_space(names, names)
    if np.abs(G.D).max() > 1e-9:
        raise RuntimeError("the measured tau depends directly on the admittance's input")
    A = G.A + G.B[:, [o]] @ G.C[[o]]
    Ga = control.ss(A, G.B[:, [a]], G.C[[a]], np.zeros((1, 1)), G.dt)
    return mg.loop_transfer(Ga, feedback_sign=+1.0)


def prediction_check(model: FullLinearModel, *, steps: int = 20, scale: float = 1e-5,
                     seed: int = 0) -> dict:
    """Linear prediction vs the nonlinear map for a random small perturbation.

    ``dz`` has entries ``scale * N(0, 1) * _fd_scale`` on every kept coordinate; the nonlinear
    deviation ``F^k(z0 + dz) - F^k(z0)`` is compared with ``A^k dz`` for ``k = 1..steps``.

    Returns:
        ``{"one_step": rel. error at k=1, "max": largest rel. error over k, "steps": steps,
        "scale": scale, "errors": per k, "worst": {"state", "nonlinear", "linear"}: the
        coordinate of the largest error at k=1, "contacts": {"equilibrium", "perturbed",
        "min_depth_m"}: the contacts of the first period from z0 and from z0 + dz (see
        :meth:`OnePeriodMap.contact_points`)}``; rel. error = ``|nonlinear - linear| /
        |linear|`` (inf-norms).
    """
    pmap = model.map
    rng = np.random.default_rng(seed)
    n_all = pmap.z0.size
    dz_all = np.zeros(n_all)
    for j in model.keep:
        dz_all[j] = scale * _fd_scale(pmap.state_names[j]) * rng.standard_normal()
    za, zb = pmap.z0 + dz_all, pmap.z0.copy()
    lin = dz_all[model.keep]
    errors = []
    for k in range(steps):
        za, _ya = pmap.step(za)
        perturbed, _ = pmap.contact_points() if k == 0 else (None, None)
        zb, _yb = pmap.step(zb)
        lin = model.A @ lin
        dev = (za - zb)[model.keep]
        errors.append(float(np.abs(dev - lin).max() / np.abs(lin).max()))
        if k == 0:  # the first period's worst coordinate and contacts, for one_step_refusal
            count, depth = pmap.contact_points()
            i = int(np.argmax(np.abs(dev - lin)))
            worst = {"state": model.state_names[i], "nonlinear": float(dev[i]),
                     "linear": float(lin[i])}
            contacts = {"equilibrium": count, "perturbed": perturbed, "min_depth_m": depth}
    return {"one_step": errors[0], "max": max(errors), "steps": steps, "scale": scale,
            "errors": errors, "worst": worst, "contacts": contacts}


#: :func:`slow_mode_check`'s agreement: the nonlinear map's decay rate within this many 1/s
#: plus this fraction of the linear model's own rate (measured at ``flat_balance``: the eight
#: slowest modes agree within 1e-4 1/s; a spurious mode of a too-small step is off by 0.8-5.3).
SLOW_MODE_RATE_TOLERANCE = (0.01, 0.05)


class LinearizationWarning(UserWarning):
    """The full robot's linear model fails a consistency check: its slowest modes disagree
    with the nonlinear map (:func:`slow_mode_check`), or the opened loop, closed again, is not
    the closed loop (:func:`closure_mismatch`)."""


def slow_mode_check(model: FullLinearModel, *, modes: int = 5, duration_s: float = 1.0,
                    scale: float = 1e-4) -> list[dict]:
    """The slowest modes' decay rates, linear model against the nonlinear one-period map.

    A second, independent look at ``max |z|``: for each of the ``modes`` eigenvalues of largest
    ``|z|`` (the neutral ones aside, one per complex pair), the equilibrium is perturbed along
    the real part of its eigenvector (largest entry ``scale`` in the finite differences' units,
    :func:`_fd_scale`: 100 times the default step), the nonlinear map is iterated for
    ``duration_s``, and the deviation from the unperturbed trajectory is projected on the
    mode's left eigenvector.  The fitted slope of ``log |projection|`` over the last 90 % of
    the window is the simulated decay rate.

    Why: at a very still equilibrium (long settles, e.g. with a slow spring-sag compensation)
    the contact solve, warm-started there, can return its starting iterate for a 1e-6
    perturbation; the Jacobian then holds nearly undamped modes that the map does not have
    (measured: ``controller.sag_compensation.time_constant_s`` 4 s, h = 1e-6: five arm modes
    with ``|z| > 1``, growing at up to +0.11 1/s, decay at -0.70 to -5.3 1/s in the map; at
    h = 1e-5 the linear model agrees).

    Returns:
        One dict per mode: ``eigenvalue`` (complex), ``abs``, ``frequency_rad_s``,
        ``linear_rate_per_s`` (``ln |z| / T``), ``simulated_rate_per_s``, ``leading_states``
        (the three largest entries of the eigenvector), ``agrees`` (within
        :data:`SLOW_MODE_RATE_TOLERANCE`).
    """
    import scipy.linalg

    pmap, keep, dt = model.map, model.keep, model.dt
    _ev, neutral = split_neutral(model.A, model.state_names)
    w, vl, vr = scipy.linalg.eig(model.A, left=True, right=True)
    candidates = [k for k in np.argsort(-np.abs(w))
                  if w[k].imag >= 0.0 and (neutral.size == 0
                                           or np.abs(neutral - w[k]).min() > 1e-12)][:modes]
    fd = np.array([_fd_scale(name) for name in model.state_names])
    n_steps = max(10, int(round(duration_s / dt)))
    z, reference = pmap.z0.copy(), []
    for _ in range(n_steps):  # the equilibrium's own drift, subtracted below
        z, _y = pmap.step(z)
        reference.append(z[keep])
    t = dt * np.arange(1, n_steps + 1)
    fit = t > 0.1 * t[-1]
    abs_tol, rel_tol = SLOW_MODE_RATE_TOLERANCE
    out = []
    for k in candidates:
        left = vl[:, k].conj() / (vl[:, k].conj() @ vr[:, k])
        x = vr[:, k].real
        z = pmap.z0.copy()
        z[keep] += scale * x / np.abs(x / fd).max()
        c = np.empty(n_steps, dtype=complex)
        for n in range(n_steps):
            z, _y = pmap.step(z)
            c[n] = left @ (z[keep] - reference[n])
        simulated = float(np.polyfit(t[fit], np.log(np.abs(c[fit])), 1)[0])
        linear = float(np.log(abs(w[k])) / dt)
        v = np.abs(vr[:, k] / fd)
        out.append({
            "eigenvalue": complex(w[k]), "abs": float(abs(w[k])),
            "frequency_rad_s": float(abs(np.angle(w[k])) / dt),
            "linear_rate_per_s": linear, "simulated_rate_per_s": simulated,
            "leading_states": [model.state_names[i] for i in np.argsort(-v)[:3]],
            "agrees": bool(abs(simulated - linear) <= abs_tol + rel_tol * abs(linear)),
        })
    return out


def warn_if_slow_modes_disagree(check: list[dict], h: float) -> None:
    """One :class:`LinearizationWarning` line for the first mode of ``check`` that disagrees."""
    bad = [r for r in check if not r["agrees"]]
    if not bad:
        return
    r = bad[0]
    warnings.warn(LinearizationWarning(
        f"full robot: {len(bad)} of the {len(check)} slowest modes of the linear model disagree "
        f"with the nonlinear map, e.g. |z| {r['abs']:.7f} at {r['frequency_rad_s']:.1f} rad/s "
        f"({r['leading_states'][0]}): {r['linear_rate_per_s']:+.3f} 1/s linear, "
        f"{r['simulated_rate_per_s']:+.3f} 1/s simulated, so max|z| and the margins are not to "
        f"be trusted; the finite-difference step h = {h:g} may be below the contact solve's "
        f"resolution at this very still equilibrium: try a larger one (slopebal margins "
        f"--fd-step 1e-5, FullRobotSetup(h=1e-5))"), stacklevel=2)


# ---- other admittance gains from one linearisation -------------------------------------------

ADMITTANCE_STATES = tuple(f"controller/admittance[{i}]" for i in range(4))


_ADMITTANCE_PORTS = ("tau", "q0", "q0_dot", "alpha")


def admittance_jacobians(params, state, inputs) -> dict:
    """Drake linearisation of a ``DiscreteAdmittance(params)`` at ``state`` (theta_d(i-1),
    tau(i-1)) and ``inputs`` (``tau``, ``q0``, ``q0_dot``, ``alpha``, 2 each): ``Phi`` (4x4)
    and ``Gamma[port]`` (4x2), exact (AutoDiffXd of its periodic update, as
    :func:`~slopebal_drake.analysis.linearization.discrete_linearization` does, with all four
    inputs at once); cached per parameters and operating point."""
    key = (params, tuple(np.asarray(state, float)),
           tuple(tuple(np.asarray(inputs[n], float)) for n in _ADMITTANCE_PORTS))
    hit = _ADMITTANCE_CACHE.get(key)
    if hit is not None:
        return hit
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    adm = DiscreteAdmittance(dataclasses.replace(params, fault_monitor=False))
    ad = adm.ToAutoDiffXd()
    ctx = ad.CreateDefaultContext()
    z = np.concatenate([np.asarray(state, float)]
                       + [np.asarray(inputs[n], float) for n in _ADMITTANCE_PORTS])
    z_ad = InitializeAutoDiff(z)[:, 0]
    ctx.SetDiscreteState(0, z_ad[0:4])
    for k, name in enumerate(_ADMITTANCE_PORTS):
        ad.GetInputPort(name).FixValue(ctx, z_ad[4 + 2 * k:6 + 2 * k])
    x_next = ad.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).CopyToVector()
    J = ExtractGradient(x_next).reshape(4, z.size)
    out = {"Phi": J[:, 0:4],
           "Gamma": {n: J[:, 4 + 2 * k:6 + 2 * k] for k, n in enumerate(_ADMITTANCE_PORTS)}}
    if len(_ADMITTANCE_CACHE) > 4096:
        _ADMITTANCE_CACHE.clear()
    _ADMITTANCE_CACHE[key] = out
    return out


_ADMITTANCE_CACHE: dict = {}


@dataclass
class GainSwap:
    """The linear loop with other admittance settings, from one finite-difference linearisation.

    The admittance's 4 states are the only states whose update depends on ``K_d``, ``B_d``,
    ``K_s`` and the formula (12)/(13); every other block sees it only through its state.  Its
    rows of ``A`` are rebuilt as ``Phi' z_adm + sum_port Gamma'_port (input_port)``, with the
    inputs' Jacobians measured on the diagram (``tau``: the F/T torque read at the tick, the
    ``tau`` rows of ``C``; ``q0``, ``q0_dot``, ``alpha``: the compensator's and filter's outputs)
    and ``Phi'``, ``Gamma'`` from Drake's linearisation of a ``DiscreteAdmittance`` with the new
    parameters (:func:`admittance_jacobians`).  The operating point is the linearised one (the
    equilibrium's small shift with the gains is neglected; spot-checked against fresh
    linearisations).  An added F/T delay of ``d`` periods is a chain of ``d`` states per axis
    between the measured and the admittance's torque.

    Args:
        model: a closed-loop :class:`FullLinearModel` (or opened at ``tau``; then the torque
            the admittance reads is the input, and :meth:`open_loop` gives the loop).
    """

    model: FullLinearModel

    def __post_init__(self):
        mdl = self.model
        self.ia = [mdl.index(n) for n in ADMITTANCE_STATES]
        info = mdl.admittance_inputs
        self.base_params = info["params"]
        self.state = info["state"]
        value = info["value"]
        self.C_in = {"q0": info["C"][0:2], "q0_dot": info["C"][2:4], "alpha": info["C"][4:6]}
        self.C_tau = mdl.C[[mdl.output_index("tau_x"), mdl.output_index("tau_y")]]
        self.inputs = {"tau": self.state[2:4] if mdl.open_loop else None,
                       "q0": value[0:2], "q0_dot": value[2:4], "alpha": value[4:6]}
        tau_now = self.state[2:4]  # at the equilibrium tau(i-1) = tau(i)
        self.inputs["tau"] = tau_now

    def params(self, **changes):
        """The linearised admittance's parameters with some changed (``K_d``, ``B_d``, ``K_s``
        as ``(x, y)``, ``compliant``)."""
        return dataclasses.replace(self.base_params, **changes)

    def rows(self, params, swap_axes=AXES) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, Gamma_tau)``: the admittance's rows of ``A`` without the torque term, and the
        4x2 gain of the torque it reads; the rows of the axes in ``swap_axes`` with ``params``,
        the others with the linearised parameters (the admittance's law is per axis, so an axis'
        rows depend on that axis' gains and formula only)."""
        jac = admittance_jacobians(params, self.state, self.inputs)
        if tuple(swap_axes) != AXES:
            base = admittance_jacobians(self.base_params, self.state, self.inputs)
            keep = [AXES.index(a) for a in AXES if a not in swap_axes]
            keep = keep + [2 + a for a in keep]
            mixed = {"Phi": jac["Phi"].copy(), "Gamma": {k: v.copy()
                                                         for k, v in jac["Gamma"].items()}}
            mixed["Phi"][keep] = base["Phi"][keep]
            for k in mixed["Gamma"]:
                mixed["Gamma"][k][keep] = base["Gamma"][k][keep]
            jac = mixed
        n = self.model.A.shape[0]
        rows = np.zeros((4, n))
        rows[:, self.ia] = jac["Phi"]
        for name, C in self.C_in.items():
            rows += jac["Gamma"][name] @ C
        return rows, jac["Gamma"]["tau"]

    def closed_loop(self, params=None, *, delay: int = 0, delay_axes=AXES,
                    swap_axes=AXES) -> np.ndarray:
        """Closed-loop ``A`` with ``params`` (on the axes ``swap_axes``, see :meth:`rows`) and
        ``delay`` added periods of F/T delay on ``delay_axes``; the delay states are appended
        after the model's states."""
        params = self.base_params if params is None else params
        mdl = self.model
        if mdl.open_loop:
            raise ValueError("closed_loop needs the closed-loop model")
        rows, G_tau = self.rows(params, swap_axes)
        axes = [AXES.index(a) for a in delay_axes] if delay else []
        n = mdl.A.shape[0]
        nd = delay * len(axes)
        A = np.zeros((n + nd, n + nd))
        A[:n, :n] = mdl.A
        A[self.ia, :n] = rows
        for a in (0, 1):
            if a in axes:
                k = axes.index(a)
                first = n + k * delay  # s_1 (newest) ... s_d (oldest)
                A[first, :n] = self.C_tau[a]
                for j in range(1, delay):
                    A[first + j, first + j - 1] = 1.0
                A[self.ia, first + delay - 1] += G_tau[:, a]
            else:
                A[self.ia, :n] += np.outer(G_tau[:, a], self.C_tau[a])
        return A

    def state_names(self, delay: int = 0, delay_axes=AXES) -> list[str]:
        """Names of :meth:`closed_loop`'s states."""
        extra = [f"delay_{a}[{j}]" for a in delay_axes for j in range(delay)] if delay else []
        return list(self.model.state_names) + extra

    def max_abs_eig(self, params=None, *, delay: int = 0, delay_axes=AXES,
                    swap_axes=AXES) -> float:
        """Largest ``|z|`` of :meth:`closed_loop` without the neutral modes."""
        A = self.closed_loop(params, delay=delay, delay_axes=delay_axes, swap_axes=swap_axes)
        ev, _neutral = split_neutral(A, self.state_names(delay, delay_axes))
        return float(np.abs(ev).max())

    def reconstruction_error(self) -> float:
        """``|rows(base) + Gamma_tau C_tau - A[adm rows]| / |A[adm rows]|`` (closed loop):
        the rebuilt rows at the linearised gains against the finite differences."""
        rows, G_tau = self.rows(self.base_params)
        if not self.model.open_loop:
            rows = rows + G_tau @ self.C_tau
        ref = self.model.A[self.ia]
        return float(np.abs(rows - ref).max() / np.abs(ref).max())


# ---- frequency responses and margins ---------------------------------------------------------


def frequency_response(sys: control.StateSpace, omega) -> np.ndarray:
    """``G(e^{j w T})`` (len(omega), outputs, inputs) of a discrete state space, by a complex
    Schur form of ``A`` and triangular solves (python-control's own evaluation takes minutes
    for the ~150 states here)."""
    import scipy.linalg

    T_s, Z = scipy.linalg.schur(np.asarray(sys.A, complex), output="complex")
    Bt = Z.conj().T @ np.asarray(sys.B, complex)
    Ct = np.asarray(sys.C, complex) @ Z
    D = np.asarray(sys.D, complex)
    n = T_s.shape[0]
    out = np.empty((len(omega), D.shape[0], D.shape[1]), complex)
    eye = np.eye(n)
    for k, w in enumerate(np.asarray(omega, float)):
        z = np.exp(1j * w * sys.dt)
        X = scipy.linalg.solve_triangular(z * eye - T_s, Bt, check_finite=False)
        out[k] = Ct @ X + D
    return out


margin_omega = mg.margin_omega


@dataclass(frozen=True)
class FullMargins:
    """:class:`~slopebal_drake.analysis.margins.Margins` of a full-robot loop, plus the phase
    margin as the smallest destabilising phase *lag*.

    python-control reports a crossover's phase margin as ``arg L + 180`` wrapped to
    [-180, 180); a crossover where ``arg L`` is between 0 and 180 deg then has a negative
    margin: -1 lies that far in the lead direction, so a phase *lead* of that size, not a lag,
    would reach it.  ``phase_margin_lag_deg`` = ``min_k (pm_k mod 360)`` over all gain crossovers is
    the lag a delay would have to add (what the delay margin divides by the frequency).
    The disk margins in ``margins`` (python-control's ``disk_margins``) bound lead and lag alike.

    A second, frequency-domain check of stability: ``nyquist_encirclements`` is python-control's
    count ``N`` of the Nyquist curve's encirclements of -1 (``control.nyquist_response``) and
    ``open_loop_unstable_poles`` the number ``P`` of ``L``'s poles outside the unit circle;
    by the Nyquist criterion the closed loop has ``N + P`` poles outside it
    (:attr:`nyquist_unstable_poles`), to compare with the eigenvalues.
    """

    margins: mg.Margins
    phase_margin_lag_deg: float
    crossovers_rad_s: tuple[float, ...]
    crossover_phase_margins_deg: tuple[float, ...]
    stability_margin: float
    nyquist_encirclements: int = 0
    open_loop_unstable_poles: int = 0

    @property
    def nyquist_unstable_poles(self) -> int:
        """Closed-loop poles outside the unit circle by the Nyquist criterion, ``N + P``."""
        return self.nyquist_encirclements + self.open_loop_unstable_poles

    def as_dict(self) -> dict:
        out = self.margins.as_dict()
        out.update(nyquist_encirclements=int(self.nyquist_encirclements),
                   open_loop_unstable_poles=int(self.open_loop_unstable_poles),
                   nyquist_unstable_poles=int(self.nyquist_unstable_poles))
        out.update(phase_margin_lag_deg=_finite_or_none(self.phase_margin_lag_deg),
                   gain_crossovers_rad_s=[float(w) for w in self.crossovers_rad_s],
                   crossover_phase_margins_deg=[float(p) for p in
                                                self.crossover_phase_margins_deg],
                   stability_margin=_finite_or_none(self.stability_margin))
        return out


def _finite_or_none(x):
    x = float(x)
    return x if math.isfinite(x) else None


def loop_margins(L: control.StateSpace, *, omega=None,
                 max_abs_eig: float | None = None) -> FullMargins:
    """Margins of a (large) loop transfer ``L`` by python-control on its frequency response.

    ``control.stability_margins`` converts a state space to a transfer function, which is
    hopeless at this order (its polynomial root finding overflows), so ``L`` is sampled on a
    dense grid (:func:`frequency_response`) and passed as a smoothed ``FRD``: python-control
    then finds the crossings (spline interpolation and ``brentq``).  The numbers have the
    meaning of :func:`~slopebal_drake.analysis.margins.compute_margins` (same delay-margin rule;
    checked equal on the reduced model in the tests).

    Args:
        L: the loop transfer (negative-feedback form).
        omega: frequency grid [rad/s]; default :func:`margin_omega`.
        max_abs_eig: closed-loop ``max |z|`` if known (e.g. without the neutral modes); else
            from ``feedback(L, 1)``.
    """
    omega = margin_omega(L.dt) if omega is None else np.asarray(omega)
    H = frequency_response(L, omega)[:, 0, 0]
    F = control.frd(H, omega, smooth=True)
    _gm, pm, sm, _wpc, wgc, _wms = control.stability_margins(F)
    gms, pms, _sms, wpcs, wgcs, _w = control.stability_margins(F, returnall=True)
    rho = mg.max_abs_eig(L) if max_abs_eig is None else float(max_abs_eig)
    stable = rho < 1.0
    # The grid cannot show the crossings at z = +-1 (the static one is this loop's, gravity
    # making the DC gain negative): mg.closest_gain_margin adds them from L itself.
    gm, wpc = mg.closest_gain_margin(gms, wpcs, L)
    gain_margin_db = 20.0 * math.log10(gm) if math.isfinite(gm) else math.inf
    delay_s, w_delay, lag = math.inf, math.nan, math.inf
    pms, wgcs = np.atleast_1d(pms), np.atleast_1d(wgcs)
    for pm_k, w_k in zip(pms, wgcs, strict=True):
        if not (w_k > 0 and math.isfinite(pm_k)):
            continue
        lag_k = float(pm_k) % 360.0
        lag = min(lag, lag_k)
        if math.radians(lag_k) / float(w_k) < delay_s:
            delay_s, w_delay = math.radians(lag_k) / float(w_k), float(w_k)
    if not stable:
        delay_s = 0.0
    dm, dgm, dpm = mg.disk_margins(L, omega=omega, stable=stable, response=H)
    # The count must run over the whole contour: python-control does not add z = 1 (w = 0)
    # and z = -1 (w = pi / T) to a grid it is given, and an open curve's phase sum rounds to
    # 0 for a loop whose curve closes on the static side just past -1 (a slow pole with
    # L(1) = -1.02: one closed-loop pole outside the circle, counted 0 on margin_omega).
    contour = np.unique(np.concatenate([[0.0], omega, [math.pi / L.dt]]))
    n_enc = int(control.nyquist_response(L, omega=contour, warn_encirclements=False).count)
    # Poles on the unit circle (e.g. an undamped mode at 1 + 2e-16) are not outside it.
    n_ol = int(np.sum(np.abs(np.linalg.eigvals(L.A)) > 1.0 + 1e-9))
    margins = mg.Margins(
        gain_margin_db=gain_margin_db,
        phase_margin_deg=float(pm) if math.isfinite(float(pm)) else math.inf,
        delay_margin_ms=1e3 * delay_s, max_abs_eig=rho, stable=bool(stable),
        gain_crossover_rad_s=float(wgc) if np.isfinite(wgc) else math.nan,
        phase_crossover_rad_s=float(wpc) if np.isfinite(wpc) else math.nan,
        delay_crossover_rad_s=w_delay, disk_margin=dm, disk_gain_margin_db=dgm,
        disk_phase_margin_deg=dpm,
    )
    return FullMargins(margins=margins, phase_margin_lag_deg=lag,
                       crossovers_rad_s=tuple(float(w) for w in wgcs),
                       crossover_phase_margins_deg=tuple(float(p) for p in pms),
                       stability_margin=float(sm), nyquist_encirclements=n_enc,
                       open_loop_unstable_poles=n_ol)


# ---- nonlinear simulations from the equilibrium ----------------------------------------------

#: A run counts as diverged if the pelvis drops or tilts past these (run.py's fall thresholds)
#: or the measured torque leaves this bound [N m].
DIVERGED_TAU_NM = 150.0


def simulate_from_equilibrium(loop: ClosedLoop, equilibrium: Equilibrium, duration: float, *,
                              board_profile: BoardProfile | None = None,
                              push: tuple[float, float, np.ndarray] | None = None,
                              chunk: float = 0.02) -> dict:
    """Simulate ``loop`` for ``duration`` seconds from ``equilibrium`` (any diagram of the same
    structure), optionally with a board profile and a push.

    Args:
        board_profile: commanded board motion (absolute times); None: the scenario's.
        push: ``(t_start, t_end, force_xy)``: a horizontal force [N] on the pelvis origin, in W.
        chunk: fall and torque checks every ``chunk`` seconds.

    Returns:
        ``{"logs": logs (from t = equilibrium time), "diverged": bool, "diverged_at": time or
        None, "error": solver message or None, "t0": start time}``.
    """
    from slopebal_drake.diagram import collect_logs
    from slopebal_drake.run import FALL_DROP_M, FALL_TILT_RAD

    diagram, plant = loop.diagram, loop.plant
    ctx = diagram.CreateDefaultContext()
    _copy_state(diagram, ctx, equilibrium.diagram, equilibrium.context)
    simulator = Simulator(diagram, ctx)
    pc = plant.GetMyMutableContextFromRoot(ctx)
    port = plant.get_applied_spatial_force_input_port()
    port.FixValue(pc, [])
    robot = loop.robot_on_board.robot
    pelvis = plant.GetBodyByName(m.PELVIS_BODY, robot)
    source = loop.robot_on_board.board_source
    profile0 = source.profile
    if board_profile is not None:
        source._profile = board_profile  # analysis only, restored below
    res = loop.controller.resultant
    t0 = equilibrium.time
    error, diverged_at = None, None
    try:
        simulator.Initialize(InitializeParams(suppress_initialization_events=True))
        z0 = plant.EvalBodyPoseInWorld(pc, pelvis).translation()[2]
        events = [t0 + duration]
        if push is not None:
            events = sorted({push[0], push[1], t0 + duration})
        t = t0
        for t_event in events:
            while t < t_event - 1e-12:
                t = min(t_event, t + chunk)
                simulator.AdvanceTo(t)
                X = plant.EvalBodyPoseInWorld(pc, pelvis)
                tilt = math.acos(float(np.clip(X.rotation().matrix()[2, 2], -1.0, 1.0)))
                tau = res.GetOutputPort("tau").Eval(res.GetMyContextFromRoot(ctx))
                if (X.translation()[2] < z0 - FALL_DROP_M or tilt > FALL_TILT_RAD
                        or not np.all(np.abs(tau) < DIVERGED_TAU_NM)):
                    diverged_at = t
                    break
            if diverged_at is not None:
                break
            if push is not None and abs(t_event - push[0]) < 1e-12:
                f = ExternallyAppliedSpatialForce()
                f.body_index = pelvis.index()
                f.p_BoBq_B = np.zeros(3)
                fx, fy = np.asarray(push[2], float)
                f.F_Bq_W = SpatialForce(np.zeros(3), np.array([fx, fy, 0.0]))
                port.FixValue(pc, [f])
            elif push is not None and abs(t_event - push[1]) < 1e-12:
                port.FixValue(pc, [])
    except RuntimeError as e:  # SAP gave up: diverged
        error = " ".join(str(e).split())[:300]
        diverged_at = float(ctx.get_time())
    finally:
        source._profile = profile0
    logs = collect_logs(loop, ctx)
    keep = logs["t"] >= t0 - 1e-9
    logs = {k: (v[..., keep] if isinstance(v, np.ndarray) and v.shape[-1:] == keep.shape
                else v) for k, v in logs.items()}
    return {"logs": logs, "diverged": diverged_at is not None, "diverged_at": diverged_at,
            "error": error, "t0": t0}


def _phasor(t, y, omega):
    """Complex amplitude ``Y`` of ``y ~ Im(Y e^{j w t}) + c + d t`` (least squares)."""
    tm = t - t.mean()
    M = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t), tm])
    coef, *_ = np.linalg.lstsq(M, y, rcond=None)
    return complex(coef[0], coef[1])


TILT_OUTPUTS = ("waist_pitch", "x_cop")

#: Added F/T delays of ``slopebal margins``' delay sweep [periods]: every other period to 250
#: (the loop's stability switches several times over this range).
DELAY_SWEEP_PERIODS = tuple(range(0, 251, 2))

#: Board-tilt frequencies of ``slopebal margins`` [Hz]: 0.2-2 Hz, denser below 1 Hz, where the
#: firm-region limit of 2 deg tilts lies on the default robot.
TILT_FREQS_HZ = (0.2, 0.35, 0.5, 0.7, 1.0, 1.5, 2.0)


def board_tilt_linear(result: FullRobotLinearization, omega) -> np.ndarray:
    """The linear model's board pitch to ``(waist_pitch, x_cop)`` response at ``omega`` [rad/s]:
    ``H(w) = G_pitch + j w G_rate`` (the board input is the commanded pitch and its exact
    rate), shape ``(len(omega), 2)``, [rad/rad] and [m/rad].  The logged ``x_cop`` at ``t`` is
    the F/T of the step before, so its column carries ``e^{-j w T}``."""
    G = result.closed.reduced().state_space(("board_pitch", "board_pitch_rate"), TILT_OUTPUTS)
    w = np.asarray(omega, float)
    Hr = frequency_response(G, w)
    H = Hr[:, :, 0] + 1j * w[:, None] * Hr[:, :, 1]
    H[:, 1] *= np.exp(-1j * w * G.dt)
    return H


def firm_region_amplitude_limit(result: FullRobotLinearization, freqs_hz) -> list[dict]:
    r"""The largest board-pitch amplitude for which the linear model keeps the COP in the logic
    estimator's firm-contact region, per frequency.

    The estimator updates only while the F/T COP is inside the region of eq. (21),
    ``x_cop^- <= x_cop <= x_cop^+`` (the scenario's ``controller.cop_region``); outside it the
    estimate is held (eq. 20) and the loop is no longer the linearised one, whose gate is open
    at the equilibrium.  A board pitch ``a sin(w t)`` moves ``x_cop`` by ``a |H_xcop(w)|`` about
    its equilibrium value ``x_eq``, so the linear model keeps the gate open while::

        a < a_max(w) = min(x_eq - x_cop^-, x_cop^+ - x_eq) / |H_xcop(w)|

    (the pitch leaves ``y_cop`` at rest on this left-right symmetric robot).

    Returns:
        one dict per frequency: ``f_hz``, ``x_cop_gain_m_per_rad`` (``|H_xcop|``),
        ``x_cop_eq_m``, ``region_m`` (``[x_cop^-, x_cop^+]``) and ``amplitude_limit_deg``
        (0 if the COP rests outside the region, the gate closed already; inf if the board
        does not move the COP at that frequency).
    """
    freqs = np.asarray(freqs_hz, float)
    return _amplitude_limits(result, freqs, board_tilt_linear(result, 2 * np.pi * freqs))


def _amplitude_limits(result: FullRobotLinearization, freqs, H) -> list[dict]:
    """:func:`firm_region_amplitude_limit` from the already computed :func:`board_tilt_linear`
    ``H`` at ``freqs`` [Hz]."""
    x_minus, x_plus = result.closed.map.loop.scenario.controller.cop_region[:2]
    x_eq = float(result.equilibrium.p_cop[0])
    gain = np.abs(np.asarray(H)[:, 1])
    room = max(0.0, min(x_eq - x_minus, x_plus - x_eq))  # 0: the COP rests outside
    return [{"f_hz": float(f), "x_cop_gain_m_per_rad": float(g), "x_cop_eq_m": x_eq,
             "region_m": [float(x_minus), float(x_plus)],
             "amplitude_limit_deg": math.degrees(room / g) if g > 0.0 else math.inf}
            for f, g in zip(freqs, gain, strict=True)]


def board_tilt_response(result: FullRobotLinearization, freqs_hz, *, amplitude_deg: float = 2.0,
                        ramp_s: float = 1.0, settle_s: float = 1.0, periods: int = 2,
                        min_window_s: float = 2.0, loop: ClosedLoop | None = None) -> list[dict]:
    """Board pitch to waist pitch and to ``x_cop``: linear model vs simulated sinusoidal tilts.

    Each frequency is one run from the equilibrium: the board's commanded pitch is its rest
    (level, or the slope it stands on) plus ``amplitude sin(w (t - t0))`` ramped in over
    ``ramp_s``; after ``settle_s`` more, a whole
    number of periods (at least ``periods`` and ``min_window_s``) is fitted (sine, cosine, offset,
    trend) for the command, the waist (pelvis) pitch in W and the F/T ``x_cop``, and compared
    with the linear model's :func:`board_tilt_linear`.

    ``loop`` simulates another diagram of the same structure instead (e.g. the estimator in
    ``always_update`` mode, whose linearisation at the equilibrium is the same: the gate is open
    there), against the same linear model.

    Returns:
        one dict per frequency: ``f_hz``, and per output ``waist_pitch``/``x_cop``:
        ``gain_sim``, ``gain_lin`` [output unit per rad], ``phase_sim_deg``, ``phase_lin_deg``,
        ``gain_error`` (``|g_sim / g_lin - 1|``), ``phase_error_deg`` (wrapped difference); and
        ``gate_closed_fraction`` (of the window), ``x_cop_range`` (simulated, [m]),
        ``board_pitch_mean_deg`` (the simulated board's, over the window),
        ``amplitude_limit_deg`` (:func:`firm_region_amplitude_limit`: above it the linear
        model itself puts the COP outside the firm region, where the gate closes).
    """
    loop = result.closed.map.loop if loop is None else loop
    eq = result.equilibrium
    outputs = TILT_OUTPUTS
    a = math.radians(amplitude_deg)
    H_all = board_tilt_linear(result, [2 * math.pi * f for f in freqs_hz])
    limits = _amplitude_limits(result, freqs_hz, H_all)
    hold = (float(eq.board[0]), float(eq.board[1]))  # about the board's rest, not level
    rows = []
    for f, Hf, limit in zip(freqs_hz, H_all, limits, strict=True):
        w = 2 * math.pi * f
        period = 1.0 / f
        n_per = max(periods, math.ceil(min_window_s / period - 1e-9))
        t_a = eq.time + ramp_s + settle_s
        t_b = t_a + n_per * period
        profile = dataclasses.replace(
            BoardProfile.sinusoid("pitch", a, period, start=eq.time, ramp_in=ramp_s),
            hold=hold)
        run = simulate_from_equilibrium(loop, eq, t_b - eq.time + 1e-3, board_profile=profile)
        logs = run["logs"]
        t = logs["t"]
        sel = (t >= t_a - 1e-9) & (t <= t_b + 1e-9)
        ts = t[sel]
        cmd = np.array([evaluate_profile(profile, tk)[1] for tk in ts])
        U = _phasor(ts, cmd, w)
        sim = {"waist_pitch": _phasor(ts, logs["pelvis_rpy"][1][sel], w) / U,
               "x_cop": _phasor(ts, logs["p_cop"][0][sel], w) / U}
        lin = {name: complex(Hf[i]) for i, name in enumerate(outputs)}
        gate = logs["gate"][0][sel]
        row = {"f_hz": float(f), "amplitude_deg": float(amplitude_deg),
               "diverged": run["diverged"], "window_s": [t_a, t_b],
               "gate_closed_fraction": float(np.mean(gate < 0.5)),
               "x_cop_range": [float(logs["p_cop"][0][sel].min()),
                               float(logs["p_cop"][0][sel].max())],
               "board_pitch_mean_deg": float(np.degrees(logs["board_angles"][1][sel].mean())),
               "amplitude_limit_deg": limit["amplitude_limit_deg"]}
        for name in outputs:
            gs, gl = abs(sim[name]), abs(lin[name])
            dphi = math.degrees(np.angle(sim[name] / lin[name]))
            row[name] = {"gain_sim": gs, "gain_lin": gl,
                         "phase_sim_deg": math.degrees(np.angle(sim[name])),
                         "phase_lin_deg": math.degrees(np.angle(lin[name])),
                         "gain_error": abs(gs / gl - 1.0), "phase_error_deg": dphi}
        rows.append(row)
    return rows


# ---- push: COM angle response vs the virtual spring-damper -----------------------------------


def _second_order_basis(t, omega_n, zeta):
    """Free responses ``[x0 = 1, v0 = 1]`` of ``y'' + 2 zeta w y' + w^2 y = 0`` (any zeta)."""
    sigma = zeta * omega_n
    wd = np.sqrt(complex(1.0 - zeta * zeta)) * omega_n
    if abs(wd) < 1e-9:
        s = t.astype(complex)
    else:
        s = np.sin(wd * t) / wd
    c = np.cos(wd * t)
    e = np.exp(-sigma * t)
    return np.real(e * (c + sigma * s)), np.real(e * s)


def fit_second_order(t, y, *, omega0: float, zeta0: float) -> dict:
    """Least-squares fit of ``y(t) = c + a phi_1(t) + b phi_2(t)`` (the free response of a
    second-order system with natural frequency ``w_n``, damping ratio ``zeta``) to samples.

    The amplitudes and offset are solved linearly for each ``(w_n, zeta)`` (variable
    projection); ``(log w_n, zeta)`` by ``scipy.optimize.least_squares`` from
    ``(omega0, zeta0)``.

    Returns:
        ``{"omega_n": [rad/s], "zeta": [-], "rms_residual": [unit of y], "rms_signal": ...}``.
    """
    import scipy.optimize

    t = np.asarray(t, float) - float(t[0])
    y = np.asarray(y, float)

    def solve(p):
        w, z = math.exp(p[0]), p[1]
        b1, b2 = _second_order_basis(t, w, z)
        M = np.column_stack([np.ones_like(t), b1, b2])
        coef, *_ = np.linalg.lstsq(M, y, rcond=None)
        return M @ coef - y, coef

    fit = scipy.optimize.least_squares(lambda p: solve(p)[0], [math.log(omega0), zeta0],
                                       bounds=([-5.0, 0.01], [8.0, 20.0]))
    r, coef = solve(fit.x)
    return {"omega_n": float(math.exp(fit.x[0])), "zeta": float(fit.x[1]),
            "rms_residual": float(np.sqrt(np.mean(r * r))),
            "rms_signal": float(np.sqrt(np.mean((y - coef[0]) ** 2)))}


def robot_inertia_about_base(plant, plant_ctx, robot) -> np.ndarray:
    """The robot's rotational inertia about B's x and y axes through B's origin [kg m^2]
    (rigid-body, at the current posture): the ``I`` of the virtual system, eq. (4)."""
    X_WB = m.base_frame_from_feet(
        *[plant.EvalBodyPoseInWorld(plant_ctx, plant.GetBodyByName(n, robot))
          for n in m.FOOT_BODIES])
    bodies = [b for b in plant.GetBodyIndices(robot)]
    M_WWo_W = plant.CalcSpatialInertia(plant_ctx, plant.world_frame(), bodies)
    M_B = M_WWo_W.Shift(X_WB.translation()).ReExpress(X_WB.rotation().inverse())
    I = M_B.CalcRotationalInertia().CopyToFullMatrix3()
    return np.array([I[0, 0], I[1, 1]])


def push_response(result: FullRobotLinearization, axis: str = "sagittal", *,
                  force: float = 50.0, duration: float = 0.02, observe_s: float = 2.0,
                  delay_s: float = 0.05, skip_s: float = 0.05) -> dict:
    """COM angle after a short horizontal push at the pelvis: simulation, linear model and the
    virtual spring-damper of eq. (4).

    The push (``force`` [N] for ``duration`` [s], +x for the sagittal axis, -y for the lateral
    one, so that the COM angle grows positive) starts ``delay_s`` after the equilibrium.  The
    COM angle in B (ground truth) from ``skip_s`` after the push to ``observe_s`` is fitted by
    :func:`fit_second_order`, for the simulation and for the linear model's prediction (its
    ``push`` input).  Predicted: ``w_n = sqrt(K_d / I)``, ``zeta = B_d / (2 sqrt(K_d I))`` with
    the admittance's gains and the robot's inertia about B's axis
    (:func:`robot_inertia_about_base`); also given for the reduced model's ``I = m l^2 + I_c``.
    """
    from slopebal_drake.analysis.reduced_model import ReducedModelParams

    a = AXES.index(axis)
    loop = result.closed.map.loop
    eq = result.equilibrium
    direction = np.array([1.0, 0.0]) if a == 1 else np.array([0.0, -1.0])
    t_push = eq.time + delay_s
    run = simulate_from_equilibrium(loop, eq, observe_s + delay_s + duration,
                                    push=(t_push, t_push + duration, force * direction))
    logs = run["logs"]
    t = logs["t"]
    com = logs["com_B"]
    theta = np.arctan2(com[0], com[2]) if a == 1 else np.arctan2(-com[1], com[2])
    sel = t >= t_push + duration + skip_s
    # linear model: the same push on the push input
    red = result.closed.reduced()
    G = red.state_space(("push_x", "push_y"), ("com_angle_x", "com_angle_y"))
    n_steps = int(round((observe_s + delay_s + duration) / G.dt))
    t_lin = eq.time + G.dt * np.arange(n_steps + 1)
    u = np.zeros((2, n_steps + 1))
    on = (t_lin >= t_push - 1e-9) & (t_lin < t_push + duration - 1e-9)
    u[:, on] = (force * direction)[:, None]
    resp = control.forced_response(G, T=t_lin - t_lin[0], U=u)
    y_lin = np.asarray(resp.outputs)[a]
    theta0 = float(np.median(theta[t < t_push]))
    sel_lin = t_lin >= t_push + duration + skip_s
    params = loop.controller.admittance.params
    K_d, B_d = params.K_d[a], params.B_d[a]
    pc = loop.plant.GetMyContextFromRoot(eq.context)
    I_plant = float(robot_inertia_about_base(loop.plant, pc, loop.robot_on_board.robot)[a])
    I_reduced = ReducedModelParams(axis="xy"[a]).I
    predicted = {}
    for name, I in (("plant_inertia", I_plant), ("reduced_model_inertia", I_reduced)):
        predicted[name] = {"I": I, "omega_n": math.sqrt(K_d / I),
                           "zeta": B_d / (2.0 * math.sqrt(K_d * I))}
    # The pendulum takes the controller's K_s as the robot's: identified for the data sheet's
    # springs only, so no prediction for a robot with scaled springs.
    if not params.compliant and loop.robot_on_board.config.spring_scale.is_nominal():
        cp = compliant_pendulum_prediction(K_d, B_d, I_plant, params.K_s[a],
                                           params.m * params.g * params.l)
        predicted["compliant_pendulum_eq13"] = {"I": I_plant, "K_s": params.K_s[a],
                                                "omega_n": cp["omega_n"], "zeta": cp["zeta"]}
    w0, z0 = predicted["plant_inertia"]["omega_n"], predicted["plant_inertia"]["zeta"]
    fit_sim = fit_second_order(t[sel], theta[sel], omega0=w0, zeta0=z0)
    fit_lin = fit_second_order(t_lin[sel_lin], y_lin[sel_lin], omega0=w0, zeta0=z0)
    ref = predicted["plant_inertia"]
    errors = {name: {"omega_error": abs(fit_sim["omega_n"] / p["omega_n"] - 1.0),
                     "zeta_error": abs(fit_sim["zeta"] / p["zeta"] - 1.0)}
              for name, p in predicted.items()}
    # The peak too: a frequency and a damping ratio can be fitted to a wrong-sized (even a
    # zero) linear response.
    peak_sim = float(np.abs(theta[sel] - theta0).max())
    peak_lin = float(np.abs(y_lin[sel_lin]).max())
    errors["linear_model"] = {"omega_error": abs(fit_sim["omega_n"] / fit_lin["omega_n"] - 1.0),
                              "zeta_error": abs(fit_sim["zeta"] / fit_lin["zeta"] - 1.0),
                              "peak_error": abs(peak_lin / peak_sim - 1.0)}
    return {
        "axis": axis, "force_n": force, "duration_s": duration, "impulse_n_s": force * duration,
        "K_d": K_d, "B_d": B_d, "compliant": params.compliant,
        "predicted": predicted, "simulation": fit_sim, "linear_model": fit_lin,
        "peak_deviation_rad": float(np.abs(theta[sel] - theta0).max()),
        "omega_error": abs(fit_sim["omega_n"] / ref["omega_n"] - 1.0),
        "zeta_error": abs(fit_sim["zeta"] / ref["zeta"] - 1.0),
        "errors": errors,
        "diverged": run["diverged"],
        "trace": {"t": t - eq.time, "theta": theta - theta0, "t_lin": t_lin - eq.time,
                  "theta_lin": y_lin},
    }


# ---- stability maps --------------------------------------------------------------------------


def gain_map(swap: GainSwap, axis: str, K_d_values, B_d_values, *,
             compliant: bool | None = None, K_s=None) -> np.ndarray:
    """``max |z|`` of the full loop over ``K_d x B_d`` of one axis (the other axis at the
    linearised gains and formula), rows = ``B_d``; ``compliant``/``K_s`` change that axis'
    formula (None: keep).  With eq. (13), which does not use ``K_s``, ``K_d`` may exceed it.
    Invalid parameters (eq. 12 with ``K_d >= K_s``) are NaN."""
    a = AXES.index(axis)
    base = swap.base_params
    rho = np.full((len(B_d_values), len(K_d_values)), np.nan)
    for i, b in enumerate(B_d_values):
        for j, k in enumerate(K_d_values):
            K_d, B_d = list(base.K_d), list(base.B_d)
            K_d[a], B_d[a] = float(k), float(b)
            changes = {"K_d": tuple(K_d), "B_d": tuple(B_d)}
            if compliant is not None:
                changes["compliant"] = compliant
            if K_s is not None:
                changes["K_s"] = tuple(K_s)
            elif not changes.get("compliant", base.compliant):
                # eq. (13) does not use K_s, but AdmittanceParams still asks K_d < K_s
                changes["K_s"] = (1e12, 1e12)
            try:
                params = swap.params(**changes)
            except ValueError:  # e.g. K_d >= K_s: not a valid admittance
                continue
            rho[i, j] = swap.max_abs_eig(params, swap_axes=(axis,))
    return rho


def delay_map(swap: GainSwap, axis: str, B_d_values, delays) -> np.ndarray:
    """``max |z|`` over ``B_d`` of one axis x added F/T delay on that axis [periods]."""
    a = AXES.index(axis)
    base = swap.base_params
    rho = np.empty((len(delays), len(B_d_values)))
    for i, d in enumerate(delays):
        for j, b in enumerate(B_d_values):
            B_d = list(base.B_d)
            B_d[a] = float(b)
            rho[i, j] = swap.max_abs_eig(swap.params(B_d=tuple(B_d)), delay=int(d),
                                         delay_axes=(axis,))
    return rho


def delay_sweep(swap: GainSwap, axis: str, delays) -> dict:
    """``max |z|`` at the linearised gains against added F/T delay on one axis [periods], and
    the runs of consecutive delays on which the loop is stable.

    Returns:
        ``{"delay_periods", "delay_ms", "max_abs_eig", "stable_windows"}``; a window is
        ``[first, last]`` delay [periods] of a run of stable points of ``delays`` (so its ends
        are known to the grid's spacing).
    """
    delays = [int(d) for d in delays]
    rho = [swap.max_abs_eig(delay=d, delay_axes=(axis,)) for d in delays]
    windows, start = [], None
    for k, (d, r) in enumerate(zip(delays, rho, strict=True)):
        if r < 1.0 and start is None:
            start = d
        if start is not None and (r >= 1.0 or k == len(delays) - 1):
            windows.append([start, d if r < 1.0 else delays[k - 1]])
            start = None
    return {"delay_periods": delays, "delay_ms": [1e3 * d * swap.base_params.T for d in delays],
            "max_abs_eig": rho, "stable_windows": windows}


def delay_sweep_figure(sweeps: dict):
    """``max |z| - 1`` against added F/T delay per axis (``sweeps``: axis -> :func:`delay_sweep`),
    the unstable stretches shaded."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(sweeps), 1, figsize=(8, 2.6 * len(sweeps) + 0.6), sharex=True,
                             squeeze=False)
    for ax, (axis, sw) in zip(axes[:, 0], sweeps.items(), strict=True):
        d = np.asarray(sw["delay_ms"])
        excess = np.asarray(sw["max_abs_eig"]) - 1.0
        ax.plot(d, excess, "k.-", ms=3, lw=0.8)
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.fill_between(d, 0, 1, where=excess >= 0.0, color="C3", alpha=0.15,
                        transform=ax.get_xaxis_transform(), label="unstable")
        ax.set_yscale("symlog", linthresh=1e-5)
        windows = ", ".join(f"{a}-{b}" for a, b in sw["stable_windows"])
        ax.set_title(f"{axis}: stable for added delays of {windows} periods", fontsize=9)
        ax.set_ylabel("max|z| - 1")
        ax.legend(fontsize=8, loc="lower right")
    axes[-1, 0].set_xlabel("added F/T delay [ms]")
    fig.tight_layout()
    return fig


#: The largest added delay [periods] :func:`first_unstable_delay` tries.
MAX_ADDED_DELAY = 200


def first_unstable_delay(swap: GainSwap, axis: str, max_delay: int = MAX_ADDED_DELAY
                         ) -> int | None:
    """Smallest added F/T delay on ``axis`` [periods] with ``max |z| > 1`` (bisection on the
    first crossing found by doubling, 1, 2, 4, ... capped at ``max_delay``; None if stable at
    every delay tried).  Only those delays and the bisection's are evaluated: an unstable
    window that lies wholly between two of them is not seen (:func:`delay_sweep` evaluates
    every delay of a range)."""
    lo, hi = 0, 1
    while swap.max_abs_eig(delay=hi, delay_axes=(axis,)) <= 1.0:
        if hi >= max_delay:
            return None
        lo, hi = hi, min(2 * hi, max_delay)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if swap.max_abs_eig(delay=mid, delay_axes=(axis,)) > 1.0:
            hi = mid
        else:
            lo = mid
    return hi


#: :func:`delay_margin_check`: the simulated added delays lie this many periods either side
#: of the first unstable one.
DELAY_CHECK_OFFSET = 3
#: Modes below this frequency [Hz] are not the ones a delay sets off (the slow sway and the
#: robot's drift decay at a delay-independent rate; :func:`delay_mode`).
DELAY_CHECK_MIN_HZ = 1.0
#: :func:`swing_growth_rate` fits the windows whose swing peak lies in this range [m]: above
#: what does not scale with the push (the equilibrium's residual motion and the simulation's
#: noise, 1e-9 m on level ground), below the soles' edges.
SWING_FIT_RANGE_M = (1e-6, 2e-2)


def delay_mode(swap: GainSwap, axis: str, delay: int, near: complex | None = None) -> dict:
    """An oscillatory mode of ``axis`` above :data:`DELAY_CHECK_MIN_HZ` in the loop with
    ``delay`` added periods on ``axis``: the least damped one, or the one nearest ``near`` in
    the z-plane (the continuation of a mode tracked over the delay).  A mode is the axis' when
    its eigenvector moves that axis' F/T COP (``x_cop`` sagittal, ``y_cop`` lateral) more than
    the other's.

    Returns:
        ``{"z", "rate_1_s": ln|z| / T, "hz": arg z / (2 pi T)}``.
    """
    A = swap.closed_loop(delay=delay, delay_axes=(axis,))
    ev, vec = np.linalg.eig(A)
    mdl = swap.model
    n = mdl.A.shape[0]
    own, other = (("x_cop", "y_cop") if axis == "sagittal" else ("y_cop", "x_cop"))
    cop = np.abs(mdl.C[[mdl.output_index(own), mdl.output_index(other)]] @ vec[:n])
    T = swap.base_params.T
    hz = np.abs(np.angle(ev)) / (2.0 * math.pi * T)
    candidates = np.flatnonzero((hz >= DELAY_CHECK_MIN_HZ) & (cop[0] > cop[1]))
    if candidates.size == 0:
        raise ValueError(f"delay_mode: the loop with {delay} periods added on {axis} has no "
                         f"oscillatory mode of that axis above {DELAY_CHECK_MIN_HZ:g} Hz")
    if near is None:
        k = candidates[np.argmax(np.abs(ev[candidates]))]
    else:
        z0 = complex(near.real, abs(near.imag))  # either of a conjugate pair
        k = candidates[np.argmin(np.abs(ev[candidates].real - z0.real
                                        + 1j * (np.abs(ev[candidates].imag) - z0.imag)))]
    z = complex(ev[k].real, abs(ev[k].imag))
    return {"z": z, "rate_1_s": math.log(abs(z)) / T, "hz": float(hz[k])}


def swing_growth_rate(t, y, hz: float, *, start_s: float = 0.3,
                      min_m: float = SWING_FIT_RANGE_M[0],
                      max_m: float = SWING_FIT_RANGE_M[1]) -> dict:
    """Growth rate [1/s] of the oscillation at ``hz`` in ``y(t)`` [m].

    The swing is ``y`` minus its moving average over one period; its peak is taken per window
    of two periods from ``start_s`` (the last window ends a period before the log does, where
    the average is ragged), and the rate is the slope of log(peak) over the first run of
    consecutive windows whose peak is within ``[min_m, max_m]`` (:data:`SWING_FIT_RANGE_M`).

    Returns:
        ``{"rate_1_s" (nan with fewer than 5 windows), "windows": how many were fitted,
        "mid_s", "peak_m", "fitted" (per window), "t", "swing"}``.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    dt = float(np.median(np.diff(t)))
    n = max(1, int(round(1.0 / (hz * dt))))
    swing = y - np.convolve(y, np.ones(n) / n, mode="same")
    width = 2.0 / hz
    starts = np.arange(start_s, t[-1] - 1.5 * width, width)
    mid = starts + 0.5 * width
    peak = np.array([np.abs(swing[(t >= a) & (t < a + width)]).max() for a in starts])
    inside = (peak >= min_m) & (peak <= max_m)
    fitted = np.zeros_like(inside)
    for k in range(len(inside)):  # the first run of consecutive windows within range
        if inside[k]:
            fitted[k] = True
        elif fitted.any():
            break
    rate = (float(np.polyfit(mid[fitted], np.log(peak[fitted]), 1)[0])
            if fitted.sum() >= 5 else math.nan)
    return {"rate_1_s": rate, "windows": int(fitted.sum()), "mid_s": mid, "peak_m": peak,
            "fitted": fitted, "t": t, "swing": swing}


def delay_margin_check(result: FullRobotLinearization, axis: str, *,
                       setup: FullRobotSetup | None = None,
                       offset: int = DELAY_CHECK_OFFSET, duration_s: float = 4.0,
                       impulse_n_s: float = 1e-2, retries: int = 2,
                       swap: GainSwap | None = None) -> dict:
    """The delay margin against the nonlinear simulation, on one axis.

    From the linear model: the first unstable added delay ``d*`` on ``axis``
    (:func:`first_unstable_delay`), the axis' mode that crosses the unit circle there, and
    that mode at ``d* - offset`` and ``d* + offset`` periods (:func:`delay_mode`).
    Simulated: the diagram with that delay between the F/T resultant's torque and the
    admittance on ``axis`` only
    (``build_diagram(admittance_tau_delay=...)``, the loop broken where the margin is), from
    the equilibrium, pushed at the pelvis along the axis (``impulse_n_s`` [N s] over 20 ms,
    0.1 s in), for ``duration_s``; the swing of the axis' F/T COP (``x_cop`` sagittal,
    ``y_cop`` lateral) at the mode's frequency and its growth rate (:func:`swing_growth_rate`).
    A bigger push stands further above what does not scale with it, so when fewer than 5
    windows lie in :data:`SWING_FIT_RANGE_M` the case is run again (up to ``retries`` times)
    with a push 10 times smaller if the swing went past the range, 10 times bigger if it fell
    below.  ``swap``: the :class:`GainSwap` of ``result.closed``, if the caller has one.
    Short of the margin the rate is the slowest decay of the oscillations near the mode's
    frequency, which may be another mode's (on an 18 deg slope, lateral: -2.5 1/s where the
    tracked mode decays at -11.0).

    Returns:
        ``{"axis", "first_unstable_delay_periods", "period_s", "cases": [{"delay_periods",
        "delay_ms", "predicted_rate_1_s", "predicted_hz", "impulse_n_s" (the push last run),
        "simulated_rate_1_s", "windows", "diverged", "side_agrees", "rate_error"}, ...],
        "agrees", "trace"}``: ``side_agrees`` when the simulated swing grows where the model
        is unstable and decays where it is stable; ``rate_error`` = |simulated / predicted -
        1|; ``agrees`` when both cases' sides agree.  ``trace``: per delay, the
        :func:`swing_growth_rate` arrays, for :func:`delay_check_figure`.
        ``cases`` is empty and ``agrees`` None if no added delay up to
        :data:`MAX_ADDED_DELAY` periods destabilises the axis, or (with a ``note``) if the
        mode that crosses is not one of the axis' oscillations above
        :data:`DELAY_CHECK_MIN_HZ`.
    """
    setup = result.setup if setup is None else setup
    swap = GainSwap(result.closed) if swap is None else swap
    first = first_unstable_delay(swap, axis)
    a = AXES.index(axis)
    eq = result.equilibrium
    out = {"axis": axis, "first_unstable_delay_periods": first, "period_s": swap.base_params.T,
           "cases": [], "trace": {}}
    # The mode that crosses the unit circle at d*, followed to d* -/+ offset.
    crossing, delays = None, []
    if first is not None:
        try:
            crossing = delay_mode(swap, axis, first)
        except ValueError:
            crossing = {"rate_1_s": 0.0}
        if crossing["rate_1_s"] <= 0.0:  # d* is set off by a real or a slow mode
            out["note"] = (f"the mode that crosses at {first} periods is not an oscillation of "
                           f"{axis} above {DELAY_CHECK_MIN_HZ:g} Hz: not checked")
        else:
            delays = [max(1, first - offset), first + offset]
    direction = np.array([1.0, 0.0]) if a == 1 else np.array([0.0, 1.0])
    for d in delays:
        mode = delay_mode(swap, axis, d, near=crossing["z"])
        loop = build_analysis_loop(setup, admittance_tau_delay={axis: d})
        impulse = impulse_n_s
        for attempt in range(retries + 1):
            run = simulate_from_equilibrium(
                loop, eq, duration_s,
                push=(eq.time + 0.1, eq.time + 0.12, impulse / 0.02 * direction))
            t = run["logs"]["t"] - eq.time
            fit = swing_growth_rate(t, run["logs"]["p_cop"][1 - a], mode["hz"])
            if fit["windows"] >= 5 or attempt == retries:
                break
            impulse *= 0.1 if fit["peak_m"].max() > SWING_FIT_RANGE_M[1] else 10.0
        unstable = d >= first
        sim = fit["rate_1_s"]
        out["cases"].append({
            "delay_periods": d, "delay_ms": 1e3 * d * swap.base_params.T,
            "predicted_rate_1_s": mode["rate_1_s"], "predicted_hz": mode["hz"],
            "impulse_n_s": impulse,
            "simulated_rate_1_s": sim, "windows": fit["windows"], "diverged": run["diverged"],
            "side_agrees": bool(np.isfinite(sim) and (sim > 0.0) == unstable),
            "rate_error": abs(sim / mode["rate_1_s"] - 1.0) if np.isfinite(sim) else None})
        out["trace"][d] = {k: fit[k] for k in ("t", "swing", "mid_s", "peak_m", "fitted")}
    out["agrees"] = all(c["side_agrees"] for c in out["cases"]) if out["cases"] else None
    return out


def delay_check_figure(checks: dict):
    """The F/T COP's swing after a push with an added delay either side of each axis' first
    unstable one (``checks``: axis -> :func:`delay_margin_check`): the swing, its fitted peaks
    (dots), and the linear model's growth rate through them (dashed)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(checks), 1, figsize=(8, 2.8 * len(checks) + 0.6),
                             squeeze=False)
    for ax, (axis, chk) in zip(axes[:, 0], checks.items(), strict=True):
        for k, case in enumerate(chk["cases"]):
            tr, color = chk["trace"][case["delay_periods"]], f"C{k}"
            inner = (tr["t"] >= 0.2) & (tr["t"] <= tr["t"][-1] - 0.2)  # the average's ends
            ax.semilogy(tr["t"][inner], np.abs(tr["swing"][inner]) * 1e3, color=color, lw=0.4,
                        alpha=0.5)
            sel = tr["fitted"]
            ax.semilogy(tr["mid_s"][sel], tr["peak_m"][sel] * 1e3, "o", color=color, ms=3,
                        label=f"{case['delay_periods']} periods: simulated "
                              f"{case['simulated_rate_1_s']:+.3f} 1/s")
            if sel.any():
                tm, lm = tr["mid_s"][sel].mean(), np.log(tr["peak_m"][sel] * 1e3).mean()
                tt = tr["mid_s"][sel]
                ax.semilogy(tt, np.exp(lm + case["predicted_rate_1_s"] * (tt - tm)), "--",
                            color=color, lw=1.0,
                            label=f"linear model {case['predicted_rate_1_s']:+.3f} 1/s at "
                                  f"{case['predicted_hz']:.1f} Hz")
        first = chk["first_unstable_delay_periods"]
        verdict = {True: "agrees", False: "DISAGREES", None: "not checked"}[chk["agrees"]]
        ax.set_title(f"{axis}: first unstable added delay {first} periods ({verdict})"
                     if first is not None else
                     f"{axis}: no added delay up to {MAX_ADDED_DELAY} periods destabilises it",
                     fontsize=9)
        ax.set_ylabel(f"|{'x' if axis == 'sagittal' else 'y'}_cop swing| [mm]")
        if chk["cases"]:
            ax.legend(fontsize=7, loc="lower right")
    axes[-1, 0].set_xlabel("time after the equilibrium [s]")
    fig.tight_layout()
    return fig


def _map_figure(x, y, rho, *, xlabel, ylabel, title, points=(), vlines=(), log=True):
    fig = mg.stability_map_figure(x, y, np.where(np.isnan(rho), np.nan, rho), xlabel=xlabel,
                                  ylabel=ylabel, title=title, points=points, vlines=vlines)
    if log:
        fig.axes[0].set_xscale("log")
        fig.axes[0].set_yscale("log")
    return fig


# ---- figures of a large loop ------------------------------------------------------------------


def bode_figure(L: control.StateSpace, margins: FullMargins, *, title: str = "",
                n: int = 2000):
    """Bode plot of ``L`` (as :func:`~slopebal_drake.analysis.margins.bode_figure`, with the
    response from :func:`frequency_response` and the margins of :func:`loop_margins`)."""
    omega = np.geomspace(0.1, 0.999 * math.pi / L.dt, n)
    H = frequency_response(L, omega)[:, 0, 0]
    mm = margins.margins
    return mg.bode_figure_from_response(
        omega, H, gain_crossovers=margins.crossovers_rad_s,
        phase_crossover=mm.phase_crossover_rad_s,
        title=f"{title}\nGM {mm.gain_margin_db:.3g} dB, PM {mm.phase_margin_deg:.3g} deg "
              f"(lag {margins.phase_margin_lag_deg:.3g} deg), DM {mm.delay_margin_ms:.3g} ms, "
              f"max|z| {mm.max_abs_eig:.6f}")


def nyquist_figure(L: control.StateSpace, *, title: str = "", radius: float = 3.0,
                   n: int = 4000):
    """Nyquist plot of ``L`` from 0 to Nyquist and mirrored, -1 marked, clipped to ``radius``."""

    omega = np.concatenate([[1e-3], np.geomspace(0.1, 0.999 * math.pi / L.dt, n)])
    H = frequency_response(L, omega)[:, 0, 0]
    return mg.nyquist_figure_from_response(H, title=title, radius=radius)


# ---- a constant slope ------------------------------------------------------------------------


def ramped_slope_setup(slope_deg: float, settings=(), *, rate_deg_s: float = 4.0,
                       h: float = 1e-6, margin_s: float = 1.0) -> FullRobotSetup:
    """A setup that linearises the robot standing on a constant board pitch of ``slope_deg``.

    The board ramps there at ``rate_deg_s`` from ``board.start_s`` (``board.pitch.ramp_to_deg``,
    ``ramp_rate_deg_s``); the first, damped settling phase lasts until the board stands still
    (:func:`board_still_from`: the ramp's smoothed corners add ``board.ramp_in_s``), plus
    :data:`SAG_SETTLE_TIME_CONSTANTS` sag time constants when ``settings`` turn the compensation
    on, plus ``margin_s``; :func:`linearize_ramped_slope` linearises it.  ``settings``: more
    ``(path, value)`` pairs, as for :class:`FullRobotSetup`.  ``h``: the finite-difference
    step; at 1e-5 the toe corners, resting 22 um deep on an 18 or 21 deg slope, lift off the
    board under a random perturbation and the model is refused (at 24 deg both steps give the
    same sway to three digits).
    """
    base = FullRobotSetup(settings=(("board.pitch.ramp_to_deg", slope_deg),
                                    ("board.pitch.ramp_rate_deg_s", rate_deg_s), *settings), h=h)
    s = analysis_scenario(base)
    sag = s.controller.sag_compensation
    still = board_still_from(s)  # -inf for a level board (slope 0): the setup's own settling
    damped = (max(still + margin_s, base.settle_damped_s)
              + (SAG_SETTLE_TIME_CONSTANTS * sag.time_constant_s if sag.enabled else 0.0))
    return base.replace(settle_damped_s=damped)


def linearize_ramped_slope(setup: FullRobotSetup, *, free_s: float = 0.05,
                           open_loop: bool = True) -> FullRobotLinearization:
    """Settle a :func:`ramped_slope_setup` and linearise it there: the first phase under the
    raised damping, then only ``free_s`` with the model's own (:func:`settle`), because the
    sway may be unstable on a steep slope and must not grow before the finite differences
    (``tools/slope_sway.py``)."""
    loop = build_analysis_loop(setup)
    equilibrium = settle(loop, setup, free_s=free_s)
    return linearize_setting(setup, open_loop=open_loop, equilibrium=equilibrium)


def oscillatory_modes(model: FullLinearModel, *, min_hz: float = 0.2,
                      max_hz: float = math.inf, count: int = 3) -> list[dict]:
    """The ``count`` oscillatory modes of ``model`` of largest ``|z|`` between ``min_hz`` and
    ``max_hz``, one per complex pair: ``eigenvalue``, ``abs``, ``rate_per_s`` (``ln |z| / T``,
    > 0: growing), ``frequency_hz`` and ``damping_ratio`` (``-rate / |s|`` of
    ``s = ln z / T``).  The sagittal sway is the first between 0.3 and 1.5 Hz (0.64-0.95 Hz
    measured; the arms ring at 2.8-3.6 Hz)."""
    out = []
    for z in sorted(model.eigenvalues(), key=lambda z: -abs(z)):
        freq = abs(np.angle(z)) / model.dt / (2.0 * math.pi)
        if z.imag <= 0.0 or not min_hz <= freq <= max_hz:
            continue
        rate = math.log(abs(z)) / model.dt
        out.append({"eigenvalue": complex(z), "abs": float(abs(z)), "rate_per_s": rate,
                    "frequency_hz": freq,
                    "damping_ratio": -rate / math.hypot(rate, 2.0 * math.pi * freq)})
        if len(out) == count:
            break
    return out


# ---- checks ----------------------------------------------------------------------------------


def sampled_state_independence(model: FullLinearModel, *, scale: float = 1e-5,
                               seed: int = 1) -> float:
    """``|F(z; resampled) - F(z; equilibrium samples)|``: the one-period map from a perturbed
    ``z`` with the plant's sampled ports as at the equilibrium, against the same map after the
    plant's initialization event re-sampled them at ``z``.  0 means they are not a state of the
    loop (see the module docstring)."""
    pmap = model.map
    rng = np.random.default_rng(seed)
    z = pmap.z0.copy()
    z[model.keep] += scale * rng.standard_normal(model.keep.size)
    a, _ = pmap.step(z)
    pmap.set_state(z)
    pmap.simulator.Initialize()  # with the plant's initialization event: re-sampled at z
    pmap.ctx.SetTime(pmap.t0)
    pmap.simulator.AdvanceTo(pmap.t0 + pmap.period)
    b = pmap.to_z(_pack(pmap.ctx))
    return float(np.abs(a - b).max())


def compliant_pendulum_prediction(K_d: float, B_d: float, I: float, K_s: float,
                                  mgl: float) -> dict:
    """Natural frequency and damping of the dominant pair of the Fig. 3 pendulum with a spring
    ``K_s`` between ``theta_d`` and the COM, closed by the stiff-robot admittance (13):
    ``I q'' = m g l q + K_s (theta_d - q)``, ``B_d theta_d' + K_d theta_d = -tau - m g l theta_d``
    with ``tau = K_s (theta_d - q)`` (linearised, continuous time; a third-order system whose
    ``K_s -> inf`` limit is eq. (4)).  For an overdamped pair: ``w_n = sqrt(p1 p2)``."""
    M = np.array([[0.0, 1.0, 0.0],
                  [(mgl - K_s) / I, 0.0, K_s / I],
                  [K_s / B_d, 0.0, -(K_s + mgl + K_d) / B_d]])
    ev = np.linalg.eigvals(M)
    cplx = ev[np.abs(ev.imag) > 1e-9]
    if cplx.size:
        p = cplx[0]
        return {"omega_n": float(abs(p)), "zeta": float(-p.real / abs(p)),
                "poles": [complex(e) for e in ev]}
    s = np.sort(ev.real)[-2:]  # the two slowest real poles
    w = math.sqrt(s[0] * s[1])
    return {"omega_n": w, "zeta": float(-(s[0] + s[1]) / (2 * w)),
            "poles": [complex(e) for e in ev]}


# ---- everything, for `slopebal margins` -------------------------------------------------------


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, complex | np.complexfloating):
        return {"re": _jsonable(float(x.real)), "im": _jsonable(float(x.imag))}
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(float(x)) else None
    return x


# The nudge that starts the destabilising check's simulations: (start after the equilibrium
# [s], duration [s], horizontal force on the pelvis in W [N]), 0.05 N s forward.  From the
# equilibrium alone an unstable loop departs only as fast as the equilibrium's residual grows,
# which depends on how exactly it was found (measured at the paper's gains: 0.8 s unnudged,
# 0.3 s nudged); the default gains' response to the same nudge is a 0.5 N m torque swing.
DESTABILISING_NUDGE = (0.01, 0.01, (5.0, 0.0))


def destabilising_check(result: FullRobotLinearization, setup: FullRobotSetup | None = None, *,
                        sim_s: float = 0.5,
                        nudge: tuple | None = DESTABILISING_NUDGE) -> dict:
    """The paper's printed admittance (:func:`paper_controller`) on the full robot: ``max |z|``
    from the gain swap and from a fresh linearisation of a diagram built with it (at the
    default's equilibrium; not an equilibrium of this setting, the Jacobian there is what is
    compared), and a nonlinear simulation of ``sim_s`` from the same state, nudged by
    ``nudge`` (:data:`DESTABILISING_NUDGE`; None: not nudged)."""
    base = result.setup if setup is None else setup
    setup_p = base.replace(controller=paper_controller(base.scenario))
    swap = GainSwap(result.closed)
    c = setup_p.controller
    params = swap.params(compliant=c.compliant, K_d=tuple(c.K_d), B_d=tuple(c.B_d))
    rho_swap = swap.max_abs_eig(params)
    with warnings.catch_warnings():  # unstable on purpose: the diagram's warning says so
        warnings.simplefilter("ignore", AdmittanceStabilityWarning)
        direct = linearize_setting(setup_p, open_loop=False, equilibrium=result.equilibrium)
    run = simulate_from_equilibrium(direct.closed.map.loop, result.equilibrium, sim_s,
                                    push=nudge_push(result.equilibrium, nudge))
    ev = direct.closed.eigenvalues()
    return {
        "controller": {"compliant": c.compliant, "K_d": list(c.K_d), "B_d": list(c.B_d),
                       "K_s": list(params.K_s)},
        "max_abs_eig_gain_swap": rho_swap,
        "max_abs_eig": direct.closed.max_abs_eig(),
        "unstable_eigenvalues": sorted((complex(e) for e in ev[np.abs(ev) > 1.0]),
                                       key=lambda e: -abs(e)),
        "simulation_diverged": run["diverged"],
        "diverged_after_s": (None if run["diverged_at"] is None
                             else run["diverged_at"] - result.equilibrium.time),
        "simulated_s": sim_s, "solver_error": run["error"],
        "nudge": None if nudge is None else {"start_s": nudge[0], "duration_s": nudge[1],
                                             "force_n": list(nudge[2])},
    }


def nudge_push(equilibrium: Equilibrium, nudge: tuple | None):
    """``nudge`` (start after the equilibrium [s], duration [s], force [N]) as the ``push``
    argument of :func:`simulate_from_equilibrium` (absolute times), or None."""
    if nudge is None:
        return None
    start, duration, force = nudge
    t0 = equilibrium.time + start
    return (t0, t0 + duration, np.asarray(force, dtype=float))


def tilt_figure(result: FullRobotLinearization, tables: dict):
    """Board pitch to waist pitch and ``x_cop``: the linear model's gain and phase over
    frequency and the simulated points (``tables``: amplitude label -> rows of
    :func:`board_tilt_response`)."""
    import matplotlib.pyplot as plt

    f = np.geomspace(0.1, 5.0, 300)
    H = board_tilt_linear(result, 2 * np.pi * f)
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    for j, (name, unit) in enumerate((("waist_pitch", "rad/rad"), ("x_cop", "m/rad"))):
        axes[0, j].loglog(f, np.abs(H[:, j]), "k-", label="linear model")
        axes[1, j].semilogx(f, np.degrees(np.angle(H[:, j])), "k-")
        for k, (amp, rows) in enumerate(tables.items()):
            fs = [r["f_hz"] for r in rows]
            axes[0, j].loglog(fs, [r[name]["gain_sim"] for r in rows], "os^"[k % 3],
                              mfc="none", label=f"simulation, {amp} deg")
            axes[1, j].semilogx(fs, [r[name]["phase_sim_deg"] for r in rows], "os^"[k % 3],
                                mfc="none")
        axes[0, j].set_title(f"board pitch -> {name}")
        axes[0, j].set_ylabel(f"gain [{unit}]")
        axes[1, j].set_ylabel("phase [deg]")
        axes[1, j].set_xlabel("frequency [Hz]")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def firm_band_figure(result: FullRobotLinearization, tables: dict, *, tol_gain: float = 0.2,
                     tol_phase_deg: float = 20.0):
    """Where the linear model holds for board tilts: its amplitude limit
    (:func:`firm_region_amplitude_limit`) over frequency, and the simulated tilts (``tables``:
    amplitude label -> rows of :func:`board_tilt_response`) marked by whether they matched the
    linear model (gain within ``tol_gain``, phase within ``tol_phase_deg``, both outputs) and
    by the fraction of the window the gate was closed."""
    import matplotlib.pyplot as plt

    f = np.geomspace(0.1, 5.0, 300)
    lim = firm_region_amplitude_limit(result, f)
    a_max = np.array([r["amplitude_limit_deg"] for r in lim])
    x_eq = lim[0]["x_cop_eq_m"]
    x_minus, x_plus = lim[0]["region_m"]
    fig, ax = plt.subplots(figsize=(8, 4.8))
    ax.loglog(f, a_max, "k-", label="linear model: COP reaches the firm region's bound")
    ax.fill_between(f, a_max, 0.0, color="0.9")
    for rows in tables.values():
        for r in rows:
            amp = r["amplitude_deg"]
            ok = all(r[n]["gain_error"] < tol_gain and abs(r[n]["phase_error_deg"]) < tol_phase_deg
                     for n in TILT_OUTPUTS)
            ax.plot(r["f_hz"], amp, "o" if ok else "x", color="C2" if ok else "C3", ms=8,
                    mfc="none", mew=1.5)
            ax.annotate(f"{100 * r['gate_closed_fraction']:.0f} %", (r["f_hz"], amp),
                        textcoords="offset points", xytext=(4, 6), fontsize=7)
    ax.plot([], [], "o", color="C2", mfc="none", label=f"simulated: matches (< {100 * tol_gain:g} "
            f"%, {tol_phase_deg:g} deg)")
    ax.plot([], [], "x", color="C3", label="simulated: does not match")
    amps = [r["amplitude_deg"] for rows in tables.values() for r in rows]
    shown = [*a_max[np.isfinite(a_max) & (a_max > 0.0)], *amps]  # a log axis: 0 and inf out
    if shown:
        ax.set_ylim(min(shown) / 3, max(shown) * 3)
    ax.set_xlabel("board pitch frequency [Hz]")
    ax.set_ylabel("board pitch amplitude [deg]")
    ax.set_title(f"gate of eq. (20) open below the line (x_cop at rest {100 * x_eq:.2f} cm, "
                 f"firm region [{100 * x_minus:g}, {100 * x_plus:g}] cm);\n"
                 "labels: share of the window with the gate closed", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig


def push_figure(pushes: dict):
    """COM angle after the push, simulation and linear model (``pushes``: axis -> result of
    :func:`push_response`)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(pushes), figsize=(6 * len(pushes), 4.2), squeeze=False)
    for ax, (axis, r) in zip(axes[0], pushes.items(), strict=True):
        tr = r["trace"]
        ax.plot(tr["t"], np.degrees(tr["theta"]), "C0", label="simulation")
        ax.plot(tr["t_lin"], np.degrees(tr["theta_lin"]), "C1--", label="linear model")
        s = r["simulation"]
        p = r["predicted"]["plant_inertia"]
        ax.set_title(f"{axis}: push {r['impulse_n_s']:.2g} N s at the pelvis\n"
                     f"fit w_n {s['omega_n']:.2f} rad/s, zeta {s['zeta']:.2f}; eq. (4) "
                     f"{p['omega_n']:.2f}, {p['zeta']:.2f}", fontsize=9)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("COM angle change [deg]")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def closed_loop_eigenvalue_figure(spectra: dict):
    """Closed-loop eigenvalues (``spectra``: label -> eigenvalues) on the unit circle, and a
    zoom near ``z = 1``."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    t = np.linspace(0, 2 * np.pi, 400)
    for j, ax in enumerate(axes):
        ax.plot(np.cos(t), np.sin(t), "k", lw=0.8)
        for k, (label, ev) in enumerate(spectra.items()):
            ax.plot(ev.real, ev.imag, "ox"[k % 2], mfc="none", color=f"C{k + 2}",
                    label=f"{label}: max|z| {np.abs(ev).max():.6f}")
        ax.set_aspect("equal")
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        if j == 1:
            ax.set_xlim(0.95, 1.01)
            ax.set_ylim(-0.03, 0.03)
            ax.set_title("zoom near z = 1")
    axes[0].legend(loc="lower left", fontsize=8)
    axes[0].set_title("full closed loop, eigenvalues (neutral modes removed)")
    fig.tight_layout()
    return fig


def run_full_margins(out_dir: str | Path, *, setup: FullRobotSetup = FullRobotSetup(),
                     grid: int = 15, freqs_hz=TILT_FREQS_HZ,
                     tilt_amplitudes_deg=(2.0, 0.2), tilt_kwargs: dict | None = None,
                     push: bool = True, maps: bool = True, progress=None,
                     lin: FullRobotLinearization | None = None) -> dict:
    """Margins of the full robot per axis, its checks and plots, written to ``out_dir``.

    Files: ``full_<axis>_{bode,nyquist,eigenvalues}.png`` (the loop broken at the admittance's
    torque input), ``full_closed_loop_eigenvalues.png`` (default and paper gains),
    ``full_<axis>_map_Kd_Bd.png`` (eq. 13, the experiments' formula),
    ``full_<axis>_map_Kd_Bd_eq12.png`` (eq. 12 with the identified ``K_s``, up to ``K_d =
    K_s``), ``full_<axis>_map_delay.png`` (``B_d`` x added F/T delay),
    ``full_board_tilt.png``, ``full_board_tilt_firm_band.png`` (:func:`firm_band_figure`),
    ``full_push.png``, ``full_delay_check.png`` (:func:`delay_margin_check`),
    ``full_delay_sweep.png`` (:func:`delay_sweep`, with the maps).

    Args:
        out_dir: folder (created).
        setup: what to linearise (default: ``flat_balance``, the experiments' controller).
        grid: points per axis of the maps.
        freqs_hz: board-tilt frequencies; tilt_amplitudes_deg: one simulated table each.
        tilt_kwargs: passed to :func:`board_tilt_response` (window lengths).
        push: run the push checks; maps: draw the stability maps.
        progress: ``f(message)`` called between stages (None: silent).
        lin: ``setup``'s linearisation if already made (:func:`linearize_setting`); None:
            made here.

    Returns:
        ``{"sagittal": {...}, "lateral": {...}, ...}``: per axis ``gain_margin_db``,
        ``phase_margin_deg``, ``delay_margin_ms``, ``max_abs_eig`` (the ``full`` entry of
        ``margins.json``) and more (see the keys), plus ``closed_loop``, ``destabilising``,
        ``board_tilt``, ``push``, ``delay_check``, ``maps``.
    """
    import matplotlib.pyplot as plt

    if lin is not None and (lin.setup != setup or lin.open is None):
        raise ValueError("lin must be linearize_setting(setup) with its open loop: it was "
                         "made for another setup, or without open_loop")
    say = progress or (lambda _msg: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if lin is None:
        say("linearising the full closed loop (settle, then finite differences)")
        lin = linearize_setting(setup)
    closed, opened = lin.closed, lin.open
    rho = closed.max_abs_eig()
    ev = closed.eigenvalues()
    order = np.argsort(-np.abs(ev))
    pred = prediction_check(closed)
    say("the slowest modes against the nonlinear map")
    slow = slow_mode_check(closed)
    warn_if_slow_modes_disagree(slow, setup.h)
    result: dict = {}
    ro = opened.reduced()
    swap = GainSwap(closed)
    params = swap.base_params
    for axis in AXES:
        a = AXES.index(axis)
        L = axis_loop_transfer(ro, axis)
        fm = loop_margins(L, max_abs_eig=rho)
        entry = fm.as_dict()
        entry.update(K_d=params.K_d[a], B_d=params.B_d[a], K_s=params.K_s[a],
                     compliant=params.compliant,
                     closed_loop_max_abs_eig_from_open=mg.max_abs_eig(L))
        # first_unstable_added_delay_periods: from the delay check below, which bisects it.
        result[axis] = entry
        label = (f"full robot {axis} (K_d {params.K_d[a]:g}, B_d {params.B_d[a]:g}, "
                 f"eq. {12 if params.compliant else 13})")
        for kind, fig in (("bode", bode_figure(L, fm, title=label)),
                          ("nyquist", nyquist_figure(L, title=label)),
                          ("eigenvalues", mg.eigenvalue_figure(L, title=label, zoom=0.05))):
            fig.savefig(out / f"full_{axis}_{kind}.png", dpi=110)
            plt.close(fig)
    result["closed_loop"] = {
        "max_abs_eig": rho, "n_states": int(closed.A.shape[0]),
        "largest_eigenvalues": [complex(e) for e in ev[order[:8]]],
        "neutral_eigenvalues": [complex(e) for e in closed.neutral_eigenvalues()],
        "closure_mismatch": lin.closure_mismatch, "closure_tolerance": CLOSURE_TOLERANCE,
        "prediction": pred,
        "slow_modes": slow, "slow_modes_agree": all(r["agrees"] for r in slow),
        "sampled_state_independence": sampled_state_independence(closed),
        "ik_residual": max(closed.ik_residual, opened.ik_residual), "fd_step": setup.h,
        "ik_tol": setup.ik_tol, "removed_coordinates": closed.removed,
        "removed_coupling": closed.removed_coupling,
        "equilibrium": {"time_s": lin.equilibrium.time,
                        "max_velocity": lin.equilibrium.max_velocity,
                        "step_residual": lin.equilibrium.step_residual,
                        "tau": lin.equilibrium.tau, "p_cop_m": lin.equilibrium.p_cop,
                        "board_deg": np.degrees(lin.equilibrium.board)},
        "evaluations": closed.evaluations + opened.evaluations,
        "gain_swap_reconstruction_error": swap.reconstruction_error(),
    }
    result["setup"] = {"scenario": setup.scenario,
                       "settings": {path: value for path, value in setup.settings}}
    say("destabilising setting: the paper's printed gains with eq. (12)")
    dest = destabilising_check(lin, setup)
    result["destabilising"] = {"paper_gains": dest}
    gs_p = swap.params(compliant=True, K_d=tuple(dest["controller"]["K_d"]),
                       B_d=tuple(dest["controller"]["B_d"]))
    A_p = swap.closed_loop(gs_p)
    fig = closed_loop_eigenvalue_figure({
        "experiments' gains, eq. (13)": ev,
        "paper's gains, eq. (12)": split_neutral(A_p, swap.state_names())[0]})
    fig.savefig(out / "full_closed_loop_eigenvalues.png", dpi=110)
    plt.close(fig)
    tables = {}
    for amp in tilt_amplitudes_deg:
        say(f"board tilts, {amp} deg at {list(freqs_hz)} Hz (simulation)")
        tables[f"{amp:g}"] = board_tilt_response(lin, freqs_hz, amplitude_deg=amp,
                                                 **(tilt_kwargs or {}))
    result["board_tilt"] = tables
    if tables:
        for name, fig in (("full_board_tilt.png", tilt_figure(lin, tables)),
                          ("full_board_tilt_firm_band.png", firm_band_figure(lin, tables))):
            fig.savefig(out / name, dpi=110)
            plt.close(fig)
        result["board_tilt_amplitude_limit"] = firm_region_amplitude_limit(lin, freqs_hz)
    if push:
        say("pushes at the pelvis (simulation)")
        pushes = {axis: push_response(lin, axis) for axis in AXES}
        fig = push_figure(pushes)
        fig.savefig(out / "full_push.png", dpi=110)
        plt.close(fig)
        result["push"] = {k: {kk: vv for kk, vv in v.items() if kk != "trace"}
                          for k, v in pushes.items()}
    say("the delay margins against simulation (an added delay on the admittance's torque, "
        f"{DELAY_CHECK_OFFSET} periods either side of the first unstable one)")
    checks = {axis: delay_margin_check(lin, axis, setup=setup, swap=swap) for axis in AXES}
    for axis, chk in checks.items():
        result[axis]["first_unstable_added_delay_periods"] = chk["first_unstable_delay_periods"]
    fig = delay_check_figure(checks)
    fig.savefig(out / "full_delay_check.png", dpi=110)
    plt.close(fig)
    result["delay_check"] = {axis: {k: v for k, v in c.items() if k != "trace"}
                             for axis, c in checks.items()}
    if maps:
        say(f"stability maps ({grid} x {grid})")
        result["maps"] = draw_stability_maps(swap, out, grid)
        say(f"added F/T delay, 0 to {DELAY_SWEEP_PERIODS[-1]} periods")
        sweeps = {axis: delay_sweep(swap, axis, DELAY_SWEEP_PERIODS) for axis in AXES}
        fig = delay_sweep_figure(sweeps)
        fig.savefig(out / "full_delay_sweep.png", dpi=110)
        plt.close(fig)
        result["delay_sweep"] = sweeps
    result["wall_time_s"] = time.perf_counter() - start
    return _jsonable(result)


def draw_stability_maps(swap: GainSwap, out: str | Path, grid: int) -> dict:
    """The full robot's stability maps per axis, as ``full_<axis>_map_{Kd_Bd, Kd_Bd_eq12,
    delay}.png`` in ``out``: ``K_d x B_d`` with the linearised formula, ``K_d x B_d`` with
    eq. (12) and the identified ``K_s`` (up to ``K_d = K_s``), and ``B_d`` x added F/T delay
    (0 to 60 periods); ``grid`` points per axis.  Returns the grids and ``max |z|`` arrays."""
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    info = {}
    base = swap.base_params
    for axis in AXES:
        a = AXES.index(axis)
        K_s = base.K_s[a]
        K_d = np.geomspace(20.0, 4000.0, grid)
        B_d = np.geomspace(2.0, 1000.0, grid)
        rho = gain_map(swap, axis, K_d, B_d)
        fig = _map_figure(K_d, B_d, rho, xlabel=f"K_d ({axis}) [N m/rad]",
                          ylabel=f"B_d ({axis}) [N m s/rad]",
                          title=f"full robot, {axis}, eq. {12 if base.compliant else 13}",
                          points=[(base.K_d[a], base.B_d[a], "experiments' gains")])
        fig.savefig(out / f"full_{axis}_map_Kd_Bd.png", dpi=110)
        plt.close(fig)
        K_d12 = np.geomspace(min(20.0, 0.05 * K_s), 0.999 * K_s, grid)
        B_d12 = np.geomspace(1.0, 1000.0, grid)
        rho12 = gain_map(swap, axis, K_d12, B_d12, compliant=True)
        paper = {"lateral": (225.0, 135.0), "sagittal": (110.0, 50.0)}[axis]
        fig = _map_figure(K_d12, B_d12, rho12, xlabel=f"K_d ({axis}) [N m/rad]",
                          ylabel=f"B_d ({axis}) [N m s/rad]",
                          title=f"full robot, {axis}, eq. (12), K_s {K_s:g}",
                          points=[(paper[0], paper[1], "paper's gains")],
                          vlines=[(K_s, "K_d = K_s")])
        fig.savefig(out / f"full_{axis}_map_Kd_Bd_eq12.png", dpi=110)
        plt.close(fig)
        B_dd = np.geomspace(5.0, 1000.0, grid)
        delays = np.unique(np.round(np.linspace(0, 60, grid)).astype(int))
        rho_d = delay_map(swap, axis, B_dd, delays)
        fig = _map_figure(B_dd, delays, rho_d, xlabel=f"B_d ({axis}) [N m s/rad]",
                          ylabel="added F/T delay [periods of T]",
                          title=f"full robot, {axis}, K_d {base.K_d[a]:g}",
                          points=[(base.B_d[a], 0.0, "experiments' gains")], log=False)
        fig.axes[0].set_xscale("log")
        fig.savefig(out / f"full_{axis}_map_delay.png", dpi=110)
        plt.close(fig)
        info[axis] = {
            "eq13": {"K_d": K_d, "B_d": B_d, "max_abs_eig": rho,
                     "stable_fraction": float(np.nanmean(rho < 1.0))},
            "eq12": {"K_d": K_d12, "B_d": B_d12, "max_abs_eig": rho12,
                     "stable_fraction": float(np.nanmean(rho12 < 1.0))},
            "delay": {"B_d": B_dd, "delay_periods": delays, "max_abs_eig": rho_d,
                      "stable_fraction": float(np.mean(rho_d < 1.0))},
        }
    return info

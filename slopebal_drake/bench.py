"""Performance benchmark: plant alone vs the closed loop at 1 kHz, per-block costs, IK statistics.

:func:`run_bench` measures, on this machine and in one process, for each contact model:

- ``plant_only_rtf``: real-time factor of the plant alone: the same robot, board (and board
  profile), contact model, time step and initial state as the experiment, the joint references
  held constant by a ``ConstantVectorSource`` (no Python controller, no sensors, no loggers);
- ``closed_loop_rtf``: the experiment's full diagram (:func:`slopebal_drake.diagram.build_diagram`:
  sensors, the controller at its scenario rate with the IK solved every tick, ground truth,
  loggers), uninstrumented;
- ``cost_ratio``: closed-loop wall time over plant-only wall time for the same simulated time
  (per repeat, the two runs back to back, then the median);
- ``blocks.<name>.median_us`` / ``p99_us`` / ``mean_us``: the cost per tick of each of the
  controller's six blocks, ``controller_tick_*_us`` their sum per tick, and the same for the other
  Python systems (sensors, ground truth, evaluation, board profile) under ``other_systems``;
- ``ik``: per-solve wall time (median, p99, max), iterations (when the solver reports them),
  failures, and the worst COM / foot / waist errors of the accepted solutions;
- ``python_callback_floor_us``: the fixed cost of one Python callback in this loop: the plant
  alone plus a chain of :data:`FLOOR_BLOCKS` no-op Python blocks (:func:`build_callback_floor`),
  timed against the plant alone, per callback; ``controller_callbacks_per_tick`` (counted in the
  instrumented run, also per block as ``blocks.<name>.callbacks_per_tick``) times it is
  ``controller_tick_floor_us``, what the controller's tick would cost if no callback did any
  work.

Every figure is the median over ``repeats`` runs.

How per-block costs are measured (in a separate, *instrumented* run of the same diagram, so that
the timers do not bias the real-time factors): while that diagram is built, the
``LeafSystem.Declare*OutputPort`` and ``Declare*UpdateEvent`` / ``Declare*PublishEvent`` methods are
temporarily replaced by versions that wrap every callback a Python system declares in a timer
(:class:`_Instrument`); the blocks' code and ports are unchanged.  The timer is *exclusive*: a
callback's time excludes the time of the other timed callbacks it triggers through port
evaluations (e.g. the estimator's update evaluating ``p_cop`` runs the resultant and the F/T
sensor, whose time is theirs), but includes the Drake framework's cost of those evaluations
(cache checks, argument conversion).  A ``Simulator`` monitor closes a tick after every step
(one step per 1 ms: the plant and every block share the period).  The wrapper's own overhead
per call is measured and reported (``timer_overhead_us``); it is not subtracted.
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from slopebal_drake.robot import model as m

#: The controller's blocks, by their names in the controller sub-diagram.
BLOCKS = ("resultant", "estimator", "filter", "compensator", "admittance", "ik")
CONTACTS = ("point", "hydroelastic")
#: Targets of the performance issue (point contact unless the key says otherwise).
TARGETS = {
    "closed_loop_rtf": 1.0,
    "closed_loop_rtf_hydroelastic": 0.5,
    "controller_tick_median_us": 500.0,
    "controller_tick_p99_us": 1000.0,
    "cost_ratio": 2.0,
}
DEFAULT_SCENARIO = "experiment_II"

# LeafSystem methods whose callback argument is wrapped: name -> (positional index, keyword).
_DECLARE = {
    "DeclareVectorOutputPort": (2, "calc"),
    "DeclareAbstractOutputPort": (2, "calc"),
    "DeclarePeriodicDiscreteUpdateEvent": (2, "update"),
    "DeclarePeriodicUnrestrictedUpdateEvent": (2, "update"),
    "DeclarePeriodicPublishEvent": (2, "publish"),
    "DeclareInitializationDiscreteUpdateEvent": (0, "update"),
    "DeclareInitializationUnrestrictedUpdateEvent": (0, "update"),
    "DeclareForcedPublishEvent": (0, "publish"),
}


class _Instrument:
    """Exclusive wall-time accounting of the Python callbacks of the systems built under it.

    Use :meth:`patch` as a context manager around the construction of a diagram; then
    :meth:`attach` to the simulator before advancing.  ``ticks[system]`` is the list of the
    system's exclusive cost per simulator step [s].
    """

    def __init__(self, clock=time.perf_counter):
        self.clock = clock
        self.systems: dict[int, object] = {}  # id -> system
        self._total: dict[int, list[float]] = {}  # id -> [seconds in the current tick]
        self.ticks: dict[int, list[float]] = {}
        self.calls: dict[int, int] = {}
        self._stack: list[float] = [0.0]  # child time of the running callbacks

    def _wrap(self, system, fn):
        key = id(system)
        if key not in self.systems:
            self.systems[key] = system
            self._total[key] = [0.0]
            self.ticks[key] = []
            self.calls[key] = 0
        total, stack, calls, clock = self._total[key], self._stack, self.calls, self.clock

        def timed(*args):
            t0 = clock()
            stack.append(0.0)
            try:
                return fn(*args)
            finally:
                dt = clock() - t0
                total[0] += dt - stack.pop()
                stack[-1] += dt
                calls[key] += 1

        return timed

    @contextlib.contextmanager
    def patch(self):
        """Wrap the callbacks of every Python LeafSystem constructed inside the block."""
        originals = {name: getattr(LeafSystem, name) for name in _DECLARE if
                     hasattr(LeafSystem, name)}
        instrument = self

        def make(name, original):
            index, keyword = _DECLARE[name]

            def declare(system, *args, **kwargs):
                if keyword in kwargs:
                    kwargs[keyword] = instrument._wrap(system, kwargs[keyword])
                elif len(args) > index and callable(args[index]):
                    args = list(args)
                    args[index] = instrument._wrap(system, args[index])
                return original(system, *args, **kwargs)

            return declare

        try:
            for name, original in originals.items():
                setattr(LeafSystem, name, make(name, original))
            yield self
        finally:
            for name, original in originals.items():
                setattr(LeafSystem, name, original)

    def reset(self) -> None:
        for key in self.ticks:
            self._total[key][0] = 0.0
            self.ticks[key] = []
            self.calls[key] = 0
        self._stack[:] = [0.0]

    def attach(self, simulator) -> None:
        """Close a tick after every simulator step."""
        pairs = [(self._total[k], self.ticks[k]) for k in self.ticks]
        status = EventStatus.DidNothing()

        def monitor(_context):
            for total, ticks in pairs:
                ticks.append(total[0])
                total[0] = 0.0
            return status

        self._pairs = pairs
        simulator.set_monitor(monitor)

    def name(self, key: int) -> str:
        return self.systems[key].get_name()

    def calls_per_tick(self) -> dict[str, float]:
        """System name -> mean number of its callbacks per tick."""
        return {self.name(k): self.calls[k] / max(len(self.ticks[k]), 1) for k in self.ticks}

    def per_tick(self) -> dict[str, np.ndarray]:
        """System name -> exclusive cost per tick [s]."""
        return {self.name(k): np.asarray(v) for k, v in self.ticks.items()}


def timer_overhead_us(n: int = 20000) -> float:
    """Exclusive time the timer reports for an empty callback [us] (the wrapper's bias)."""
    inst = _Instrument()

    class _Dummy:
        def get_name(self):
            return "dummy"

    fn = inst._wrap(_Dummy(), lambda: None)
    for _ in range(n):
        fn()
    key = next(iter(inst.systems))
    return float(inst._total[key][0] / n * 1e6)


def _stats_us(x) -> dict:
    """median / p99 / mean / max of seconds, in microseconds."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return {"median_us": None, "p99_us": None, "mean_us": None, "max_us": None}
    return {
        "median_us": float(np.median(x) * 1e6),
        "p99_us": float(np.percentile(x, 99) * 1e6),
        "mean_us": float(np.mean(x) * 1e6),
        "max_us": float(np.max(x) * 1e6),
    }


def _median(values):
    vals = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.median(vals)) if vals else None


def _median_of_dicts(dicts: list[dict]) -> dict:
    """Key-wise median of a list of (nested) dicts of numbers."""
    out = {}
    for key in dicts[0]:
        vals = [d.get(key) for d in dicts]
        if isinstance(vals[0], dict):
            out[key] = _median_of_dicts(vals)
        elif isinstance(vals[0], bool):
            out[key] = any(vals)
        elif isinstance(vals[0], (int, float)) or vals[0] is None:
            out[key] = _median(vals)
        else:
            out[key] = vals[0]
    return out


# --------------------------------------------------------------------------------------------
# The two diagrams.
# --------------------------------------------------------------------------------------------
def _scenario(name: str, contact: str):
    from slopebal_drake.scenario import load_scenario, validate

    s = load_scenario(name)
    s.contact = contact
    validate(s)
    return s


def _plant_only_builder(scenario):
    """(builder, handles): the plant of :func:`build_plant_only`, not yet built."""
    from slopebal_drake.diagram import plant_config_from_scenario
    from slopebal_drake.robot.plant import build_robot_on_board

    config = plant_config_from_scenario(scenario)  # the closed loop's plant, exactly
    builder = DiagramBuilder()
    handles = build_robot_on_board(builder, config)
    desired = m.desired_state_from_posture(handles.plant, handles.robot, handles.posture)
    hold = builder.AddNamedSystem("posture_hold", ConstantVectorSource(desired))
    builder.Connect(hold.get_output_port(), handles.plant.get_desired_state_input_port(
        handles.robot))
    return builder, handles


def build_plant_only(scenario):
    """The experiment's plant (robot, board, profile, contact, time step, initial state), with
    the joint references held constant at the initial posture; no Python controller.

    Returns:
        (diagram, RobotOnBoard handles).
    """
    builder, handles = _plant_only_builder(scenario)
    return builder.Build(), handles


class _NoopBlock(LeafSystem):
    """The least a periodic Python block does: one 2-vector input read by a discrete update
    every ``period`` s into a 2-vector state, which one output port copies out."""

    def __init__(self, period: float):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", 2)
        self.DeclareDiscreteState(2)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("y", 2, self._calc,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _update(self, context, discrete_state):
        discrete_state.set_value(self._u.Eval(context))

    def _calc(self, context, output):
        output.SetFromVector(context.get_discrete_state_vector().value())


#: No-op blocks in the callback-floor diagram.
FLOOR_BLOCKS = 20


def build_callback_floor(scenario, n_blocks: int = FLOOR_BLOCKS):
    """:func:`build_plant_only` plus a chain of ``n_blocks`` :class:`_NoopBlock` s at the
    controller's period: block k's update reads block k-1's output (the first reads a constant),
    so each tick runs ``2 n_blocks - 1`` Python callbacks that do nothing.  Timed against the
    plant alone, it gives the fixed cost of one Python callback in this loop.

    Returns:
        (diagram, RobotOnBoard handles).
    """
    builder, handles = _plant_only_builder(scenario)
    source = builder.AddNamedSystem("floor_source", ConstantVectorSource(np.ones(2)))
    upstream = source.get_output_port()
    for k in range(n_blocks):
        block = builder.AddNamedSystem(f"noop_{k}", _NoopBlock(scenario.controller.period_s))
        builder.Connect(upstream, block.get_input_port())
        upstream = block.get_output_port()
    return builder.Build(), handles


def _pelvis_fell(plant, robot, context, z0) -> bool:
    from slopebal_drake.run import FALL_DROP_M, FALL_TILT_RAD

    X = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(context),
                                  plant.GetBodyByName(m.PELVIS_BODY, robot))
    tilt = math.acos(float(np.clip(X.rotation().matrix()[2, 2], -1.0, 1.0)))
    return bool(X.translation()[2] < z0 - FALL_DROP_M or tilt > FALL_TILT_RAD)


def _timed_run(diagram, plant, robot, sim_seconds, instrument=None) -> dict:
    """Advance a fresh simulator by ``sim_seconds``; wall time of ``AdvanceTo`` only."""
    simulator = Simulator(diagram)
    simulator.Initialize()
    context = simulator.get_context()
    pc = plant.GetMyContextFromRoot(context)
    z0 = plant.EvalBodyPoseInWorld(pc, plant.GetBodyByName(m.PELVIS_BODY, robot)).translation()[2]
    if instrument is not None:
        instrument.reset()
        instrument.attach(simulator)
    error = None
    cpu_start = time.process_time()
    start = time.perf_counter()
    try:
        simulator.AdvanceTo(sim_seconds)
    except RuntimeError as e:  # a solver error: report it, keep the timing
        error = " ".join(str(e).split())[:300]
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu_start
    sim_time = float(context.get_time())
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "sim_s": sim_time,
        "rtf": sim_time / wall if wall > 0 else float("nan"),
        "cpu_rtf": sim_time / cpu if cpu > 0 else float("nan"),
        "fell": _pelvis_fell(plant, robot, context, z0),
        "error": error,
    }


class _IkRecorder:
    """Wraps one ComIkProgram's ``solve`` to keep every result's errors and iterations."""

    def __init__(self, ik_block):
        self.block = ik_block
        program = ik_block.program
        self._solve = program.solve
        self.results = []

        def solve(*args, **kwargs):
            result = self._solve(*args, **kwargs)
            self.results.append(result)
            return result

        program.solve = solve

    def reset(self):
        self.results = []
        self.block.reset_stats()

    def summary(self) -> dict:
        ik = self.block
        wall = np.asarray(ik.solve_wall_times)
        ok = [r for r in self.results if r.success]
        iters = [getattr(r, "iterations", None) for r in self.results]
        iters = [i for i in iters if i is not None and i >= 0]
        solvers = sorted({getattr(r, "solver", "snopt") for r in self.results})
        s = _stats_us(wall)
        return {
            "n_solves": int(wall.size),
            "solve_median_us": s["median_us"],
            "solve_p99_us": s["p99_us"],
            "solve_max_us": s["max_us"],
            "iterations_median": float(np.median(iters)) if iters else None,
            "iterations_max": int(max(iters)) if iters else None,
            "failures": int(wall.size - sum(ik.solve_success)),
            "solvers": ",".join(solvers),
            "fallbacks": int(sum(1 for r in self.results if getattr(r, "fallback", False))),
            "max_com_error_m": max((r.com_error for r in ok), default=None),
            "max_foot_position_error_m": max((r.foot_position_error for r in ok), default=None),
            "max_foot_angle_error_deg": (
                math.degrees(max(r.foot_angle_error for r in ok)) if ok else None),
            "max_waist_angle_error_deg": (
                math.degrees(max(r.waist_angle_error for r in ok)) if ok else None),
        }


def bench_contact(contact: str, *, sim_seconds: float, repeats: int,
                  scenario: str = DEFAULT_SCENARIO, log=print) -> dict:
    """All figures for one contact model (medians over ``repeats``)."""
    from slopebal_drake.diagram import build_diagram

    s = _scenario(scenario, contact)
    plant_diagram, handles = build_plant_only(s)
    floor_diagram, floor_handles = build_callback_floor(s)
    loop = build_diagram(s)
    instrument = _Instrument()
    with instrument.patch():
        loop_i = build_diagram(s)
    recorder = _IkRecorder(loop_i.controller.ik)
    block_names = {getattr(loop_i.controller, attr).get_name(): attr for attr in
                   ("resultant", "estimator", "filter", "compensator", "admittance", "ik")}
    runs = []
    for k in range(repeats):
        plant_run = _timed_run(plant_diagram, handles.plant, handles.robot, sim_seconds)
        floor_run = _timed_run(floor_diagram, floor_handles.plant, floor_handles.robot,
                               sim_seconds)
        loop.controller.ik.reset_stats()
        closed = _timed_run(loop.diagram, loop.plant, loop.robot_on_board.robot, sim_seconds)
        closed_ik = loop.controller.ik.timing_stats()
        recorder.reset()
        inst = _timed_run(loop_i.diagram, loop_i.plant, loop_i.robot_on_board.robot,
                          sim_seconds, instrument)
        ticks = instrument.per_tick()
        calls = instrument.calls_per_tick()
        blocks = {block_names[n]: {**_stats_us(ticks[n]), "callbacks_per_tick": calls[n]}
                  for n in ticks if n in block_names}
        n_ticks = round(floor_run["sim_s"] / s.controller.period_s)
        floor_us = ((floor_run["wall_s"] - plant_run["wall_s"]) / (2 * FLOOR_BLOCKS - 1)
                    / max(n_ticks, 1) * 1e6)
        controller_calls = sum(calls[n] for n in calls if n in block_names)
        controller = sum(ticks[n] for n in ticks if n in block_names)
        python = sum(ticks.values())
        other = {n: _stats_us(t) for n, t in sorted(ticks.items()) if n not in block_names}
        run = {
            "plant_only_rtf": plant_run["rtf"],
            "closed_loop_rtf": closed["rtf"],
            "cost_ratio": closed["wall_s"] / plant_run["wall_s"],
            "plant_only_wall_s": plant_run["wall_s"],
            "closed_loop_wall_s": closed["wall_s"],
            # The same from the process's CPU time (less sensitive to other processes on the
            # machine than wall time; equal to it on an idle machine).
            "plant_only_cpu_rtf": plant_run["cpu_rtf"],
            "closed_loop_cpu_rtf": closed["cpu_rtf"],
            "cost_ratio_cpu": closed["cpu_s"] / plant_run["cpu_s"],
            "simulated_s": closed["sim_s"],
            "instrumented_closed_loop_rtf": inst["rtf"],
            "blocks": {b: blocks[b] for b in BLOCKS if b in blocks},
            "controller_tick_median_us": _stats_us(controller)["median_us"],
            "controller_tick_p99_us": _stats_us(controller)["p99_us"],
            "controller_tick_mean_us": _stats_us(controller)["mean_us"],
            "python_tick_median_us": _stats_us(python)["median_us"],
            # The fixed cost of one Python callback in this loop (no-op blocks vs the plant
            # alone), and what the controller's callbacks would cost if each did nothing.
            "python_callback_floor_us": floor_us,
            "controller_callbacks_per_tick": controller_calls,
            "controller_tick_floor_us": controller_calls * floor_us,
            "python_tick_mean_us": _stats_us(python)["mean_us"],
            "other_systems": other,
            "ik": recorder.summary(),
            "ik_closed_loop_solve_median_us": closed_ik.get("wall_median", math.nan) * 1e6,
            "fell": bool(closed["fell"] or inst["fell"] or plant_run["fell"]),
            "plant_only_fell": bool(plant_run["fell"] or floor_run["fell"]),
            "errors": [e for e in (plant_run["error"], floor_run["error"], closed["error"],
                                   inst["error"]) if e],
        }
        runs.append(run)
        log(f"  {contact} repeat {k + 1}/{repeats}: plant-only RTF {run['plant_only_rtf']:.3f}, "
            f"closed-loop RTF {run['closed_loop_rtf']:.3f}, cost ratio {run['cost_ratio']:.2f}, "
            f"controller tick median {run['controller_tick_median_us']:.0f} us")
    summary = _median_of_dicts([{k: v for k, v in r.items() if k != "errors"} for r in runs])
    summary["errors"] = sorted({e for r in runs for e in r["errors"]})
    summary["repeats"] = runs
    return summary


# --------------------------------------------------------------------------------------------
# Entry point, table.
# --------------------------------------------------------------------------------------------
def _metadata(scenario_name: str) -> dict:
    from slopebal_drake.experiments import run_metadata

    meta = run_metadata(_scenario(scenario_name, "point"))
    meta.pop("seed", None)
    meta["machine"] = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "loadavg_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }
    return meta


ROWS = (
    ("plant_only_rtf", "plant-only RTF", ".3f"),
    ("closed_loop_rtf", "closed-loop RTF", ".3f"),
    ("cost_ratio", "cost ratio", ".2f"),
    ("plant_only_cpu_rtf", "plant-only RTF (CPU time)", ".3f"),
    ("closed_loop_cpu_rtf", "closed-loop RTF (CPU time)", ".3f"),
    ("cost_ratio_cpu", "cost ratio (CPU time)", ".2f"),
    ("controller_tick_median_us", "controller tick median [us]", ".0f"),
    ("controller_tick_p99_us", "controller tick p99 [us]", ".0f"),
    ("python_tick_median_us", "all Python systems, tick median [us]", ".0f"),
    ("controller_callbacks_per_tick", "controller callbacks per tick", ".1f"),
    ("python_callback_floor_us", "one no-op Python callback [us]", ".1f"),
    ("controller_tick_floor_us", "controller callbacks x no-op cost [us]", ".0f"),
    ("instrumented_closed_loop_rtf", "closed-loop RTF, instrumented", ".3f"),
)


def format_table(bench: dict) -> str:
    """The printed table: one column per contact model."""
    contacts = [c for c in CONTACTS if c in bench]
    rows = [("quantity", *contacts)]

    def fmt(v, f):
        return "-" if v is None else format(v, f)

    for key, label, f in ROWS:
        rows.append((label, *(fmt(bench[c].get(key), f) for c in contacts)))
    for b in BLOCKS:
        rows.append((f"  {b} median / p99 [us]", *(
            f"{fmt(bench[c]['blocks'].get(b, {}).get('median_us'), '.0f')} / "
            f"{fmt(bench[c]['blocks'].get(b, {}).get('p99_us'), '.0f')}" for c in contacts)))
    others = sorted({n for c in contacts for n in bench[c]["other_systems"]})
    for n in others:
        rows.append((f"  ({n}) mean [us/tick]", *(
            fmt(bench[c]["other_systems"].get(n, {}).get("mean_us"), ".1f") for c in contacts)))
    for key, label, f in (
        ("solve_median_us", "IK solve median [us]", ".0f"),
        ("solve_p99_us", "IK solve p99 [us]", ".0f"),
        ("solve_max_us", "IK solve max [us]", ".0f"),
        ("iterations_median", "IK iterations median", ".1f"),
        ("iterations_max", "IK iterations max", ".0f"),
        ("failures", "IK failures", ".0f"),
        ("fallbacks", "IK fallbacks to SNOPT", ".0f"),
        ("max_com_error_m", "IK max COM error [m]", ".1e"),
        ("max_foot_position_error_m", "IK max foot error [m]", ".1e"),
        ("max_foot_angle_error_deg", "IK max foot angle error [deg]", ".1e"),
    ):
        rows.append((label, *(fmt(bench[c]["ik"].get(key), f) for c in contacts)))
    rows.append(("fell", *(str(bench[c]["fell"]) for c in contacts)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def run_bench(out_dir, *, sim_seconds: float = 2.0, repeats: int = 3,
              contacts=CONTACTS, scenario: str = DEFAULT_SCENARIO, verbose: bool = True) -> dict:
    """Run the benchmark, write ``out_dir/bench.json``, print the table; returns the dict.

    Args:
        out_dir: output folder (created).
        sim_seconds: simulated seconds per run (each repeat runs the plant alone, the closed
            loop and the instrumented closed loop for this long).
        repeats: runs per figure; the medians are reported (each run is under ``repeats``).
        contacts: contact models, a subset of ``("point", "hydroelastic")``.
        scenario: the scenario (default Experiment II).
        verbose: print progress and the table.
    """
    from slopebal_drake.experiments import write_json

    contacts = tuple(contacts)
    bad = [c for c in contacts if c not in CONTACTS]
    if bad or not contacts:
        raise ValueError(f"contacts must be a non-empty subset of {CONTACTS} (got {contacts})")
    if not (sim_seconds > 0 and math.isfinite(sim_seconds)):
        raise ValueError(f"sim_seconds must be > 0 (got {sim_seconds})")
    if int(repeats) != repeats or repeats < 1:
        raise ValueError(f"repeats must be an integer >= 1 (got {repeats})")
    log = print if verbose else (lambda *_: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    s = _scenario(scenario, "point")
    bench = {
        "settings": {
            "scenario": scenario,
            "sim_seconds": float(sim_seconds),
            "repeats": int(repeats),
            "contacts": list(contacts),
            "time_step_s": s.time_step_s,
            "controller_period_s": s.controller.period_s,
            "ik_every_tick": True,
        },
        "targets": dict(TARGETS),
        "metadata": _metadata(scenario),
        "timer_overhead_us": timer_overhead_us(),
    }
    start = time.perf_counter()
    for contact in contacts:
        log(f"bench {scenario} [{contact}]: {repeats} x {sim_seconds:g} s")
        bench[contact] = bench_contact(contact, sim_seconds=sim_seconds, repeats=int(repeats),
                                       scenario=scenario, log=log)
    bench["metadata"]["machine"]["loadavg_end"] = (
        list(os.getloadavg()) if hasattr(os, "getloadavg") else None)
    bench["metadata"]["bench_wall_s"] = time.perf_counter() - start
    write_json(out_dir / "bench.json", bench)
    if verbose:
        print(format_table(bench))
        print(f"wrote {out_dir / 'bench.json'}")
    return bench


__all__ = ["BLOCKS", "CONTACTS", "FLOOR_BLOCKS", "TARGETS", "build_callback_floor",
           "build_plant_only", "format_table", "run_bench",
           "timer_overhead_us"]

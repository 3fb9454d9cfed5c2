"""Command line: ``slopebal <command> ...``.

Commands (argparse subcommands):

* ``slopebal run NAME_OR_YAML --out DIR [options]``: run the joint-controller demo ``stand``, a
  shipped scenario (``experiment_I``, ``experiment_II``, ``experiment_III``, ...) or a scenario
  YAML file, writing ``metrics.json``, logs and plots into ``DIR``;
* ``slopebal reproduce --out DIR``: the paper's three experiments (six scenarios: Experiment I
  at the paper's impact, at 0.64 m/s, on the rigid variant and with 16x springs; II; III), a
  table of this run's numbers beside the paper's;
* ``slopebal margins --out DIR``: stability margins of the reduced model and of the full robot
  (``margins.json``);
* ``slopebal sweep SPEC.yaml --out DIR [--workers N] [--scheduler ADDRESS]``: a parameter study
  on Dask (:mod:`slopebal_drake.sweep`).

Other commands (``reproduce``, ``margins``, ``bench``, ...) register with :func:`command`; new
experiments with :func:`register_experiment`. A bad argument prints one line naming it and exits
with status 2 (no traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT), as a shell reports it


class UsageError(Exception):
    """A bad command-line argument; the message names it."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

    def error(self, message):  # noqa: D102 (argparse API)
        raise UsageError(message)


# --------------------------------------------------------------------------------------------
# Argument types.
# --------------------------------------------------------------------------------------------
def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0.0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a finite positive number, got {text!r}")
    return value


def _in_range(convert, noun: str, low, high) -> Callable[[str], float]:
    """argparse type: ``convert(text)`` in ``[low, high]`` (``>= low`` without ``high``),
    checked while parsing, so that a bad value is refused before anything (e.g. ``--out``) is
    made; NaN is refused too."""
    fmt = (lambda v: f"{v:g}") if convert is float else str
    allowed = f"in [{fmt(low)}, {fmt(high)}]" if high is not None else f">= {fmt(low)}"

    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {noun} {allowed}, got {text!r}") from None
        if not (value >= low and (high is None or value <= high)):
            raise argparse.ArgumentTypeError(f"must be {allowed} (got {text})")
        return value

    return parse


def float_in_range(low: float, high: float) -> Callable[[str], float]:
    """argparse type: a number in ``[low, high]``."""
    return _in_range(float, "a number", low, high)


def int_in_range(low: int, high: int | None = None) -> Callable[[str], int]:
    """argparse type: an integer in ``[low, high]`` (``>= low`` without ``high``)."""
    return _in_range(int, "an integer", low, high)


def out_dir(text: str) -> str:
    """argparse type of ``--out``: a folder path; an empty one would silently mean ``.``."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a folder path, got {text!r}")
    return text


# --------------------------------------------------------------------------------------------
# Experiments (targets of `slopebal run NAME`).
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Experiment:
    """A runnable experiment.

    Attributes:
        name: the NAME of ``slopebal run NAME``.
        help: one-line description.
        add_arguments: adds the experiment's options to an ArgumentParser.
        run: ``run(args) -> dict`` writes its outputs into ``args.out``, returns metrics.
    """

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], dict]


EXPERIMENTS: dict[str, Experiment] = {}


def register_experiment(exp: Experiment) -> Experiment:
    """Make ``exp`` runnable as ``slopebal run <exp.name>``."""
    EXPERIMENTS[exp.name] = exp
    return exp


def resolve_experiment(name: str) -> Experiment:
    """The experiment named ``name``: a registered one, a shipped scenario, or a YAML path.

    Raises:
        UsageError: if there is no such experiment, or the scenario file is invalid.
    """
    exp = EXPERIMENTS.get(name)
    if exp is not None:
        return exp
    from slopebal_drake.scenario import ScenarioError, builtin_scenarios, load_scenario

    if name in builtin_scenarios() or name.endswith((".yaml", ".yml")):
        try:
            scenario = load_scenario(name)
        except ScenarioError as e:
            raise UsageError(f"argument NAME: {e}") from None
        return Experiment(scenario.name, scenario.description or "a scenario",
                          _scenario_arguments, lambda args: _run_scenario(scenario, args))
    raise UsageError(
        f"argument NAME: unknown experiment {name!r} (choose from {_run_names()}, or give a "
        "scenario .yaml path)"
    )


def replacement(text: str) -> tuple[str, Callable]:
    """argparse type of ``--replace BLOCK=MODULE:NAME``: a controller block and the factory
    (a System class, or any zero-argument callable returning a System) that replaces it.
    ``MODULE`` is an importable module or a path to a ``.py`` file."""
    import importlib
    import importlib.util

    from slopebal_drake.controller import REPLACEABLE

    block, sep, target = text.partition("=")
    module_name, sep2, attr = target.rpartition(":")
    if not sep or not sep2 or not module_name or not attr:
        raise argparse.ArgumentTypeError(f"expected BLOCK=MODULE:NAME, got {text!r}")
    if block not in REPLACEABLE:
        raise argparse.ArgumentTypeError(
            f"{block!r} is not a replaceable controller block (allowed: {', '.join(REPLACEABLE)})")
    try:
        if module_name.endswith(".py"):
            path = Path(module_name)
            if not path.is_file():
                raise FileNotFoundError(f"no file {module_name!r}")
            spec = importlib.util.spec_from_file_location(path.stem, path)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
        else:
            module = importlib.import_module(module_name)
    except Exception as e:  # the user's module: any error it raises on import
        raise argparse.ArgumentTypeError(
            f"cannot import {module_name!r}: {type(e).__name__}: {e}") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise argparse.ArgumentTypeError(f"{module_name!r} has no callable {attr!r}")
    return block, factory


def scenario_setting(text: str) -> tuple[str, float | str]:
    """argparse type of ``--set PATH=VALUE``: a scenario field's dotted path (as in a study's
    ``set:``, e.g. ``board.friction``, ``controller.K_d[1]``, or the derived
    ``impact_speed_m_s``) and its value, a number where it reads as one (``true`` / ``false``
    for 1 / 0), else text (``contact=hydroelastic``)."""
    path, sep, value = (part.strip() for part in text.partition("="))
    if not sep or not path or not value:
        raise argparse.ArgumentTypeError(f"expected PATH=VALUE, got {text!r}")
    if value.lower() in ("true", "false"):
        return path, float(value.lower() == "true")
    try:
        return path, float(value)
    except ValueError:
        return path, value


def _scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=positive_float, default=None,
                        help="simulated seconds (default: the scenario's)")
    parser.add_argument("--contact", choices=("point", "hydroelastic"), default=None,
                        help="contact model (default: the scenario's)")
    parser.add_argument("--html", action="store_true",
                        help="also write DIR/replay.html: an offline Meshcat replay of the run")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--replace", type=replacement, action="append", default=[],
                        metavar="BLOCK=MODULE:NAME",
                        help="swap a controller block for your own system (repeatable): "
                             "MODULE is a module or a .py path, NAME a System class or factory; "
                             "see the README, 'Swap a block'")
    _add_set_option(parser, "set a scenario field (repeatable; applied in order, derived "
                            "parameters such as impact_speed_m_s last, then --duration and "
                            "--contact): board.friction=0.3, controller.K_d[1]=300, "
                            "impact_speed_m_s=0.64, contact=hydroelastic")


def _add_set_option(parser: argparse.ArgumentParser, help_text: str) -> None:
    """``--set PATH=VALUE`` (repeatable) into ``args.settings``, as ``(path, value)`` pairs."""
    parser.add_argument("--set", type=scenario_setting, action="append", default=[],
                        metavar="PATH=VALUE", dest="settings", help=help_text)


def _apply_overrides(scenario, args):
    from slopebal_drake.scenario import ScenarioError, validate

    if getattr(args, "settings", None):  # reproduce has no --set
        from slopebal_drake.sweep import apply_settings

        try:  # as a study's set: applies them (derived parameters last)
            apply_settings(scenario, args.settings)
        except ScenarioError as e:
            raise UsageError(f"argument --set: {e}") from None
    if args.duration is not None:
        scenario.duration_s = args.duration
    if args.contact is not None:
        scenario.contact = args.contact
    try:
        validate(scenario)
        if scenario.impact.enabled:  # the strike point needs the model: checked before a run
            from slopebal_drake.diagram import impact_target_point

            impact_target_point(scenario)
    except ScenarioError as e:
        raise UsageError(str(e)) from None
    return scenario


def _run_scenario(scenario, args) -> dict:
    from slopebal_drake.controller import ReplacementError
    from slopebal_drake.experiments import comparison_rows, format_table, run_scenario

    scenario = _apply_overrides(scenario, args)
    replace = dict(args.replace) or None
    try:
        metrics = run_scenario(scenario, args.out, progress=not args.quiet, html=args.html,
                               replace=replace)
    except ReplacementError as e:  # a replacement breaking the controller's port contract
        raise UsageError(f"argument --replace: {e}") from None
    print(f"{scenario.name}: {scenario.description}")
    print(format_table(comparison_rows(metrics)))
    print(f"wrote {Path(args.out) / 'metrics.json'}")
    return metrics


def _stand_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=positive_float, default=5.0, help="seconds (5)")
    parser.add_argument("--contact", choices=("point", "hydroelastic"), default="point",
                        help="contact model (point)")
    parser.add_argument("--variant", choices=("series_elastic", "rigid"), default="series_elastic",
                        help="robot variant (series_elastic)")


def _run_stand(args: argparse.Namespace) -> dict:
    from slopebal_drake.stand import StandConfig, run_stand

    config = StandConfig(duration=args.duration, contact=args.contact, variant=args.variant)
    return run_stand(args.out, config)


register_experiment(
    Experiment(
        "stand",
        "hold the nominal posture with the joint controllers on the level board",
        _stand_arguments,
        _run_stand,
    )
)


# --------------------------------------------------------------------------------------------
# Commands (subcommands of `slopebal`).
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Command:
    """A subcommand: ``configure(subparser)`` adds its arguments, ``main(args) -> int`` runs."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    main: Callable[[argparse.Namespace, list[str]], int]


COMMANDS: dict[str, Command] = {}


def command(name: str, help: str, configure: Callable[[argparse.ArgumentParser], None]):
    """Decorator registering ``main(args, rest) -> exit status`` as subcommand ``name``."""

    def wrap(main):
        COMMANDS[name] = Command(name, help, configure, main)
        return main

    return wrap


def _configure_run(parser: argparse.ArgumentParser) -> None:
    # NAME is optional and -h is our own flag so that `run --help` prints this parser's help and
    # `run NAME --help` the experiment's (whose options only exist once NAME is known).
    parser.add_argument("name", metavar="NAME_OR_YAML", nargs="?",
                        help="stand, a shipped scenario (experiment_I, experiment_II, "
                             "experiment_III, ...) or a scenario .yaml path")
    parser.add_argument("-h", "--help", action="store_true",
                        help="show this help (with NAME: that experiment's options) and exit")
    # --out is declared here too, so that `run --out DIR NAME` does not take DIR for NAME.
    parser.add_argument("--out", type=out_dir, metavar="DIR",
                        help="output folder (required with NAME)")
    parser.usage = "%(prog)s [-h] NAME_OR_YAML --out DIR [NAME's options]"
    parser.set_defaults(run_parser=parser)


def _run_names() -> str:
    from slopebal_drake.scenario import builtin_scenarios

    return ", ".join([*EXPERIMENTS, *builtin_scenarios()])


@command("run", "run one experiment by name and write its outputs into --out", _configure_run)
def _main_run(args: argparse.Namespace, rest: list[str]) -> int:
    if args.name is None:
        if not args.help:
            raise UsageError("the following arguments are required: NAME_OR_YAML")
        args.run_parser.print_help()
        print(f"\nNAME_OR_YAML is one of: {_run_names()}; or a scenario .yaml path.\n"
              "`slopebal run NAME --help` lists NAME's options.")
        return 0
    if args.out is not None:
        rest = ["--out", args.out, *rest]
    if args.help:
        rest = [*rest, "--help"]
    exp = resolve_experiment(args.name)
    parser = _Parser(prog=f"slopebal run {exp.name}", description=exp.help)
    parser.add_argument("--out", type=out_dir, required=True, metavar="DIR",
                        help="output folder")
    exp.add_arguments(parser)
    exp_args = parser.parse_args(rest)
    out = Path(exp_args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"argument --out: {str(out)!r} exists and is not a directory")
    created = not out.exists()
    _check_writable(out)
    try:
        metrics = exp.run(exp_args)
    except (UsageError, KeyboardInterrupt):  # refused, or Ctrl-C: leave no empty folder behind
        _remove_if_empty(out, created)
        raise
    if exp.name in EXPERIMENTS:  # the demos print their metrics; scenarios print a table
        print(json.dumps(metrics, indent=2))
    failed = bool(metrics.get("errors"))
    return 1 if failed else 0


def _remove_if_empty(out: Path, created: bool) -> None:
    """Remove ``out`` if this command created it and nothing was written into it."""
    if created and out.is_dir() and not any(out.iterdir()):
        out.rmdir()


def _check_writable(out: Path) -> None:
    """Fail early, with one line, if ``out`` cannot be created or written."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".slopebal_write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise UsageError(f"argument --out: cannot write to {str(out)!r} ({e.strerror})") from None


REPRODUCE = ("experiment_I", "experiment_I_slow", "experiment_I_rigid",
             "experiment_I_stiff_springs", "experiment_II", "experiment_III")


#: Default of ``reproduce --jobs``: each scenario is one single-threaded simulation.
DEFAULT_REPRODUCE_JOBS = max(1, min(2, os.cpu_count() or 1))


def _configure_reproduce(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=out_dir, required=True, metavar="DIR",
                        help="output folder")
    parser.add_argument("--contact", choices=("point", "hydroelastic"), default=None,
                        help="contact model (default: each scenario's)")
    parser.add_argument("--duration-scale", type=positive_float, default=1.0,
                        help="scale every scenario's duration (1.0)")
    parser.add_argument("--no-html", action="store_true",
                        help="skip the replay.html written for each experiment")
    parser.add_argument("--jobs", type=int_in_range(1, 16), default=DEFAULT_REPRODUCE_JOBS,
                        help="scenarios run at once, each in its own process (min(2, CPUs) = "
                             f"{DEFAULT_REPRODUCE_JOBS}); 1 runs them here, one after another, "
                             "with a progress bar per run")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _worker_init() -> None:
    """A reproduce worker process prints the package's warnings as the CLI does."""
    warnings.showwarning = _show_warning


def _run_reproduce(scenarios: dict, out: Path, args: argparse.Namespace) -> dict:
    """Run the scenarios into ``out/<name>``; returns their ``metrics.json`` contents by name,
    in the order given.  With ``args.jobs > 1`` they run in that many spawned processes (each
    run is deterministic and independent, so the numbers are the same as one by one)."""
    from slopebal_drake.experiments import run_scenario

    html = not args.no_html
    if args.jobs == 1:
        return {name: run_scenario(s, out / name, progress=not args.quiet, html=html)
                for name, s in scenarios.items()}
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tqdm.auto import tqdm

    context = multiprocessing.get_context("spawn")  # no forked copy of a running Drake
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=context,
                             initializer=_worker_init) as pool:
        futures = {name: pool.submit(run_scenario, s, out / name, progress=False, html=html)
                   for name, s in scenarios.items()}
        with tqdm(total=len(futures), unit="scenario", disable=args.quiet,
                  desc=f"reproduce ({args.jobs} processes)") as bar:
            for future in as_completed(futures.values()):
                future.result()  # a worker's exception is raised here
                bar.update()
        return {name: future.result() for name, future in futures.items()}


@command("reproduce", "run the paper's three experiments (six scenarios: " + ", ".join(REPRODUCE)
         + ") into --out, with the paper's numbers",
         _configure_reproduce)
def _main_reproduce(args: argparse.Namespace, rest: list[str]) -> int:
    from slopebal_drake.experiments import comparison_rows, format_table, write_json
    from slopebal_drake.scenario import load_scenario

    out = Path(args.out)
    _check_writable(out)
    scenarios = {}
    for name in REPRODUCE:  # every scenario checked before any runs
        scenario = load_scenario(name)
        scenario.duration_s *= args.duration_scale
        ns = argparse.Namespace(duration=None, contact=args.contact)
        scenarios[name] = _apply_overrides(scenario, ns)
    summary, failed = {}, False
    for name, metrics in _run_reproduce(scenarios, out, args).items():
        rows = comparison_rows(metrics)
        summary[name] = {"rows": rows, "fell": metrics["fell"]}
        failed |= bool(metrics.get("errors"))
        print(f"\n{name}: {scenarios[name].description}")
        print(format_table(rows))
    options = {"contact": args.contact or "each scenario's", "duration_scale": args.duration_scale}
    write_json(out / "summary.json", {"options": options, "experiments": summary})
    (out / "summary.md").write_text(_markdown_summary(summary, options))
    print(f"\nwrote {out / 'summary.md'}")
    return 1 if failed else 0


def _markdown_summary(summary: dict, options: dict) -> str:
    lines = [f"`slopebal reproduce`: contact {options['contact']}, durations x "
             f"{options['duration_scale']:g}", ""]
    for name, entry in summary.items():
        # The README's column order: the paper's number before this run's.
        lines += [f"### {name}", "", "| quantity | paper | this run |", "|---|---|---|"]
        cells = [[str(c).replace("|", "\\|") for c in row] for row in entry["rows"]]
        lines += [f"| {quantity} | {paper} | {this_run} |" for quantity, this_run, paper in cells]
        lines.append("")
    return "\n".join(lines)


def _num(value, digits: int = 2) -> str:
    """A margin for the console: ``value`` rounded; ``-`` for None (absent, or not finite:
    ``margins.json`` writes inf and nan as null)."""
    return "-" if value is None else f"{value:.{digits}f}"


def _configure_margins(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=out_dir, required=True, metavar="DIR",
                        help="output folder")
    parser.add_argument("--grid", type=int_in_range(3, 401), default=61,
                        help="stability-map grid size, 3 to 401 (61; the full robot's maps "
                             "use at most 15)")
    parser.add_argument("--skip-full", action="store_true",
                        help="reduced model only (the full robot's linearisation and its "
                             "simulated checks take several minutes)")
    # The range is full_robot's MIN_FD_STEP, MAX_FD_STEP (not imported here: drake is slow to
    # load for --help; tests/test_cli_errors.py checks they agree).
    parser.add_argument("--fd-step", type=float_in_range(1e-6, 1e-5), default=None,
                        metavar="H",
                        help="the full robot's finite-difference step, 1e-6 to 1e-5 (1e-6; "
                             "a larger one when the slowest modes' check warns)")
    _add_set_option(parser, "set a field of the full robot's scenario (flat_balance, the "
                            "experiments' controller; repeatable, as for run): "
                            "controller.K_d[1]=300, controller.sag_compensation.enabled=1. "
                            "The reduced model is the paper's Fig. 3 and takes none")


def _configure_scenario(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", metavar="NAME_OR_YAML",
                        help="a shipped scenario (experiment_I, experiment_II, ...) or a "
                             "scenario .yaml path")
    parser.add_argument("--out", metavar="FILE", default=None,
                        help="write the YAML to FILE instead of printing it")


@command("scenario", "print a scenario as YAML with every field filled in (the defaults too), "
         "to copy, edit and run with `slopebal run FILE.yaml`", _configure_scenario)
def _main_scenario(args: argparse.Namespace, rest: list[str]) -> int:
    from pydrake.common.yaml import yaml_dump_typed

    from slopebal_drake.scenario import ScenarioError, load_scenario

    try:  # an unknown name, a missing file and a bad field are its one-line errors
        scenario = load_scenario(args.name)
    except ScenarioError as e:
        raise UsageError(f"argument NAME_OR_YAML: {e}") from None
    # Fields left at None (a board axis without a ramp, K_s identified per variant) are not
    # written: leaving them out of a scenario file means the same.
    text = (f"# Scenario {scenario.name!r} with every field filled in (`slopebal scenario "
            f"{args.name}`).\n# Fields, units and allowed values: slopebal_drake/scenario.py. "
            "Run an edited copy with\n# `slopebal run FILE.yaml --out DIR`.\n"
            + yaml_dump_typed(scenario))
    if args.out is None:
        print(text, end="")
        return 0
    path = Path(args.out)
    try:
        path.write_text(text)
    except OSError as e:
        raise UsageError(f"argument --out: cannot write {str(path)!r} ({e.strerror})") from None
    print(f"wrote {path}")
    return 0


@command("margins", "stability margins of the reduced model and of the full robot into "
         "--out/margins.json", _configure_margins)
def _main_margins(args: argparse.Namespace, rest: list[str]) -> int:
    from slopebal_drake.analysis.full_robot import (
        MAX_ADDED_DELAY,
        FullRobotSetup,
        analysis_scenario,
        run_full_margins,
    )
    from slopebal_drake.analysis.margins import (
        MARGIN_OUTPUTS,
        run_reduced_margins,
        write_margins_json,
    )
    from slopebal_drake.experiments import remove_previous_outputs

    setup = FullRobotSetup(settings=getattr(args, "settings", []))
    if args.fd_step is not None:
        setup = setup.replace(h=args.fd_step)
    if getattr(args, "skip_full", False):  # both options are the full robot's
        for option, what, given in (("--fd-step", "is the full robot's", args.fd_step),
                                    ("--set", "sets the full robot's scenario", setup.settings)):
            if given:
                raise UsageError(f"argument {option}: it {what}, which --skip-full skips; "
                                 "drop one of them")
    if setup.settings:
        from slopebal_drake.scenario import ScenarioError

        try:  # checked before the reduced model's minutes
            analysis_scenario(setup)
        except ScenarioError as e:
            raise UsageError(f"argument --set: {e}") from None
    out = Path(args.out)
    _check_writable(out)
    # margins.json merges the sections this command writes: an earlier run's must go first.
    remove_previous_outputs(out, MARGIN_OUTPUTS)
    reduced = run_reduced_margins(out, grid=args.grid)
    path = write_margins_json(out, reduced=reduced)
    sections = [("reduced", reduced)]
    if not getattr(args, "skip_full", False):
        from slopebal_drake.analysis.full_robot import LinearizationError, NeutralModeError

        # The full robot's maps come from one linearisation but each point is an eigenvalue
        # problem of ~150 states: at most 15 x 15.
        try:
            full = run_full_margins(out, grid=min(args.grid, 15), setup=setup,
                                    progress=lambda msg: print(f"full robot: {msg}", flush=True))
        except (LinearizationError, NeutralModeError) as e:
            print(f"slopebal margins: the full robot's analysis failed: {e} (the reduced "
                  f"model's section is in {path})", file=sys.stderr)
            return 1
        path = write_margins_json(out, full=full)
        sections.append(("full", full))
    for name, section in sections:
        for axis, m in section.items():
            if isinstance(m, dict) and "max_abs_eig" in m and "gain_margin_db" in m:
                print(f"{name} {axis}: max|z| = {m['max_abs_eig']:.6f}, "
                      f"GM = {_num(m['gain_margin_db'])} dB, "
                      f"PM = {_num(m['phase_margin_deg'])} deg, "
                      f"delay margin = {_num(m['delay_margin_ms'])} ms, "
                      f"disk margins = {_num(m.get('disk_gain_margin_db'))} dB "
                      f"with +-{_num(m.get('disk_phase_margin_deg'))} deg")
    closed_loop = dict(sections).get("full", {}).get("closed_loop", {})
    slow = closed_loop.get("slow_modes")
    if slow:
        rates = ", ".join(f"{r['linear_rate_per_s']:+.4f} / {r['simulated_rate_per_s']:+.4f}"
                          for r in slow)
        verdict = "agree" if closed_loop["slow_modes_agree"] else "DISAGREE (see the warning)"
        print(f"full closed loop: the {len(slow)} slowest modes' rates [1/s], linear model / "
              f"nonlinear map: {rates}: they {verdict}")
    for axis, chk in dict(sections).get("full", {}).get("delay_check", {}).items():
        if chk["cases"]:
            rates = ", ".join(f"{c['delay_periods']} periods {c['predicted_rate_1_s']:+.3f} / "
                              + ("-" if c["simulated_rate_1_s"] is None
                                 else f"{c['simulated_rate_1_s']:+.3f}") for c in chk["cases"])
            print(f"full {axis}: first unstable added delay "
                  f"{chk['first_unstable_delay_periods']} periods; the swing's rate [1/s], "
                  f"linear model / simulation: {rates}: they "
                  f"{'agree' if chk['agrees'] else 'DISAGREE'}")
        elif chk.get("note"):
            print(f"full {axis}: the delay margin against simulation: {chk['note']}")
        elif chk.get("first_unstable_delay_periods") is None:
            print(f"full {axis}: no added delay up to {MAX_ADDED_DELAY} periods destabilises "
                  "the loop (nothing to check by simulation)")
    print(f"wrote {path}")
    return 0


def _configure_compare(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("a", metavar="A", help="a metrics.json or margins.json, or a folder "
                        "written by run, reproduce or margins")
    parser.add_argument("b", metavar="B", help="the same for the other run")
    parser.add_argument("--rtol", type=float_in_range(0.0, 1.0), default=1e-6,
                        help="relative tolerance for numbers, 0 to 1 (1e-6)")
    parser.add_argument("--atol", type=float_in_range(0.0, 1e6), default=1e-12,
                        help="absolute tolerance for numbers, 0 to 1e6 (1e-12)")
    parser.add_argument("--ignore", action="append", default=[], metavar="PATTERN",
                        help="leave out the values whose dotted path matches this fnmatch "
                             "pattern, e.g. 'variants.*.fell' (repeatable); the real-time "
                             "factor, wall times and metadata are never compared")


@command("compare", "compare two runs' numbers (metrics.json, margins.json or their folders) "
         "value by value; exit status 0 if they agree, 1 if not", _configure_compare)
def _main_compare(args: argparse.Namespace, rest: list[str]) -> int:
    from slopebal_drake.compare import CompareError, compare_paths, format_comparison

    try:
        c = compare_paths(args.a, args.b, rtol=args.rtol, atol=args.atol,
                          ignore=tuple(args.ignore))
    except CompareError as e:
        raise UsageError(str(e)) from None
    print(format_comparison(c, args.a, args.b))
    return 0 if c.agree else 1


def _configure_bench(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=out_dir, required=True, metavar="DIR",
                        help="output folder")
    parser.add_argument("--seconds", type=positive_float, default=2.0,
                        help="simulated seconds per run (2)")
    parser.add_argument("--repeats", type=int_in_range(1), default=3,
                        help="runs per figure, medians (3)")
    parser.add_argument("--contact", choices=("point", "hydroelastic", "both"), default="both",
                        help="contact model(s) (both)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


@command("bench", "benchmark: plant alone vs closed loop at 1 kHz, per-block costs, into "
         "--out/bench.json", _configure_bench)
def _main_bench(args: argparse.Namespace, rest: list[str]) -> int:
    from slopebal_drake.bench import CONTACTS, format_table, run_bench

    out = Path(args.out)
    _check_writable(out)
    contacts = CONTACTS if args.contact == "both" else (args.contact,)
    bench = run_bench(out, sim_seconds=args.seconds, repeats=args.repeats, contacts=contacts,
                      verbose=not args.quiet)
    if args.quiet:
        print(format_table(bench))
    errors = [e for c in contacts for e in bench[c]["errors"]]
    return 1 if errors else 0


def _study_names() -> str:
    from slopebal_drake.sweep import builtin_studies

    return ", ".join(builtin_studies())


def _configure_sweep(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", metavar="SPEC",
                        help="a study spec .yaml, or a shipped one (" + _study_names() + ")")
    parser.add_argument("--out", type=out_dir, required=True, metavar="DIR",
                        help="output folder")
    parser.add_argument("--workers", type=int, default=2,
                        help="local worker processes (2); ignored with --scheduler")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="address of an existing Dask scheduler (e.g. tcp://host:8786) "
                             "instead of a local cluster; tried for 10 s before anything "
                             "is written")
    parser.add_argument("--retry-errors", action="store_true",
                        help="also rerun the runs recorded as errors")
    parser.add_argument("--rerun-stale", action="store_true",
                        help="rerun the runs that --out holds from other code (another "
                             "version of this package or of Drake); without it such a "
                             "folder is refused")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


@command("sweep", "run a parameter study (Dask) into --out: one file per run, CSV tables, "
         "figures", _configure_sweep)
def _main_sweep(args: argparse.Namespace, rest: list[str]) -> int:
    from slopebal_drake.sweep import (
        OtherCodeError,
        SchedulerError,
        StudyError,
        load_study,
        run_study,
        stale_runs,
    )

    try:
        spec = load_study(args.spec)
    except StudyError as e:
        raise UsageError(f"argument SPEC: {e}") from None
    if not args.scheduler and not 1 <= args.workers <= 256:
        raise UsageError(f"argument --workers: must be in [1, 256] (got {args.workers})")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"argument --out: {str(out)!r} exists and is not a directory")
    created = not out.exists()
    _check_writable(out)
    try:
        outcome = run_study(spec, out, workers=args.workers, scheduler=args.scheduler,
                            progress=not args.quiet, retry_errors=args.retry_errors,
                            rerun_stale=args.rerun_stale)
    except SchedulerError as e:  # raised before anything was written
        _remove_if_empty(out, created)
        raise UsageError(f"argument --scheduler: {e}") from None
    except OtherCodeError as e:  # raised before anything was written
        raise UsageError(f"argument --out: {e}") from None
    print(f"{spec.name}: {len(outcome.ran)} run now ({len(outcome.failed)} failed), "
          f"{len(outcome.skipped)} already done, {outcome.wall_s:.1f} s")
    stale = stale_runs(spec, out)
    if stale:
        print(f"{len(stale)} recorded run(s) in {out / 'runs'} are not runs of this spec "
              "(another study, or an earlier version of this one) and are left out of its "
              "tables")
    for path in outcome.tables:
        if path.suffix == ".csv":
            print(f"wrote {path}")
    return 1 if outcome.failed else 0


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subparser per registered command."""
    parser = _Parser(prog="slopebal", description="Humanoid balance on changing slopes (Drake).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for cmd in COMMANDS.values():
        # `run` declares its own -h (see _configure_run); the others get argparse's.
        cmd.configure(sub.add_parser(cmd.name, help=cmd.help, description=cmd.help,
                                     add_help=cmd.name != "run"))
    return parser


def build_command_parser(name: str, prog: str) -> argparse.ArgumentParser:
    """The parser of one command on its own, for a script that runs only that command
    (``benchmarks/run_bench.py``): its usage line and errors name ``prog``."""
    cmd = COMMANDS[name]
    parser = _Parser(prog=prog, description=cmd.help, add_help=name != "run")
    cmd.configure(parser)
    parser.set_defaults(command=name)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """The package's own warnings as one line on stderr; others as Python prints them."""
    if category.__module__.startswith("slopebal_drake"):
        print(f"slopebal: warning: {message}", file=sys.stderr if file is None else file)
    else:
        _PYTHON_SHOWWARNING(message, category, filename, lineno, file, line)


_PYTHON_SHOWWARNING = warnings.showwarning


def main(argv: list[str] | None = None, *, command: str | None = None,
         prog: str = "slopebal") -> int:
    """Entry point of the ``slopebal`` console script; returns the exit status.

    With ``command`` (e.g. ``"bench"``), ``argv`` holds that command's options only and the
    usage line and error messages name ``prog`` instead of ``slopebal COMMAND``.
    """
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser() if command is None else build_command_parser(command, prog)
    try:
        args, rest = parser.parse_known_args(argv)
        cmd = COMMANDS[args.command]
        if rest and cmd.name != "run":
            raise UsageError(f"unrecognized arguments: {' '.join(rest)}")
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return cmd.main(args, rest)
    except UsageError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # stdout closed early (e.g. piped into head): not an error
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:  # Ctrl-C: one line, the shell's status for SIGINT
        print(f"\n{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

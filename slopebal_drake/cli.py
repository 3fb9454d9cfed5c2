"""Command line: ``slopebal <command> ...``.

Commands (argparse subcommands):

* ``slopebal run NAME --out DIR [options]``: run one experiment of :data:`EXPERIMENTS` by name
  (for now ``stand``); each experiment declares its own options.

Other commands (``reproduce``, ``margins``, ``bench``, ...) register with :func:`command`; new
experiments with :func:`register_experiment`. A bad argument prints one line naming it and exits
with status 2 (no traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

EXIT_USAGE = 2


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
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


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
    """The experiment named ``name`` (later: also a scenario YAML path).

    Raises:
        UsageError: if there is no such experiment.
    """
    exp = EXPERIMENTS.get(name)
    if exp is None:
        raise UsageError(
            f"argument NAME: unknown experiment {name!r} (choose from {', '.join(EXPERIMENTS)})"
        )
    return exp


def _stand_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=positive_float, default=5.0, help="seconds (5)")
    parser.add_argument("--contact", choices=("point", "hydroelastic"), default="point")
    parser.add_argument("--variant", choices=("series_elastic", "rigid"), default="series_elastic")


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
    parser.add_argument("name", metavar="NAME", help="experiment: " + ", ".join(EXPERIMENTS))


@command("run", "run one experiment by name and write its outputs into --out", _configure_run)
def _main_run(args: argparse.Namespace, rest: list[str]) -> int:
    exp = resolve_experiment(args.name)
    parser = _Parser(prog=f"slopebal run {exp.name}", description=exp.help)
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    exp.add_arguments(parser)
    exp_args = parser.parse_args(rest)
    out = Path(exp_args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"argument --out: {str(out)!r} exists and is not a directory")
    metrics = exp.run(exp_args)
    print(json.dumps(metrics, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subparser per registered command."""
    parser = _Parser(prog="slopebal", description="Humanoid balance on changing slopes (Drake).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for cmd in COMMANDS.values():
        cmd.configure(sub.add_parser(cmd.name, help=cmd.help, add_help=False))
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``slopebal`` console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    try:
        args, rest = parser.parse_known_args(argv)
        cmd = COMMANDS[args.command]
        if rest and cmd.name != "run":
            raise UsageError(f"unrecognized arguments: {' '.join(rest)}")
        return cmd.main(args, rest)
    except UsageError as exc:
        print(f"slopebal: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # stdout closed early (e.g. piped into head): not an error
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

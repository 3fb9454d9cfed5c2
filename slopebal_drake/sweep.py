"""Parameter studies: a study spec expanded into scenario runs, executed on Dask distributed.

A **study spec** is a YAML file loaded with ``pydrake.common.yaml.yaml_load_typed`` into
:class:`StudySpec` (unknown keys, wrong types and out-of-range values are one-line
:class:`StudyError` messages naming the field, as for scenarios).  Specs ship in
``slopebal_drake/studies/`` (``envelope``, ``impact_threshold``, ``robustness`` and their small
``_ci`` variants); :func:`load_study` takes a shipped name or a path.

A study has a base scenario and, for each estimator mode in ``estimator_modes``:

- ``grid``: families of runs over the cartesian product of one or two axes (each axis sets one
  or more scenario fields to ``value * scale``);
- ``bisection``: the largest value of one parameter the robot survives, by bisection;
- ``monte_carlo``: ``samples`` draws of random parameters, seeded (sample ``i`` draws from
  ``numpy.random.default_rng([seed, i])``, so a sample does not depend on how many there are).

Parameters are dotted scenario paths (``board.pitch.sinusoids[0].amplitude_deg``; a list is
grown by one default element when the index equals its length; a number set on a ``bool`` or
``int`` field must be 0/1 or whole; a ``set:`` value may also be a string, for the text fields
such as ``contact`` or ``robot_variant``; axes, bisections and draws are numbers) or derived
parameters (:data:`DERIVED`):
``impact_speed_m_s`` (sets the pendulum's release angle), ``K_s_error_x`` / ``K_s_error_y``
(the controller's ``K_s`` is the identified one times ``1 + e``).

Spec format (every field but one of ``grid`` / ``bisection`` / ``monte_carlo`` optional; a
path with ``[i]`` must be quoted inside a flow list ``[...]`` and written in block style as a
``set:`` key)::

    name: my_study                      # file-name-safe
    description: "..."
    base: experiment_II                 # shipped scenario name, or a .yaml path (spec-relative)
    duration_s: 10.0                    # simulated seconds (default: the base's)
    set:                                # settings of every run, path: number or string
      contact: hydroelastic
      board.start_s: 0.5
    estimator_modes: [logic, always_update, none, imu_pi, cop_integral]
    grid:                               # each family: 1 or 2 axes, cartesian product
      - name: pitch_sine
        set:
          board.pitch.sinusoids[0].phase_deg: 90.0
        axes:
          - name: p2p_deg
            values: [4, 8, 12]
            paths: ["board.pitch.sinusoids[0].amplitude_deg", board.pitch.offset_deg]
            scales: [0.5, -0.5]         # each path gets value * scale
          - {name: period_s, values: [1, 2], paths: ["board.pitch.sinusoids[0].period_s"]}
    bisection:                          # per mode: the largest value survived
      - {name: impact_speed, parameter: impact_speed_m_s, low: 0.2, high: 2.5,
         tolerance: 0.02, max_iterations: 7}
    monte_carlo:
      samples: 50
      seed: 7
      parameters:                       # kind: uniform (low, high) | normal (mean, std) |
        - {path: controller.mass_error, kind: uniform, low: -0.2, high: 0.2}   # choice (values)
        - {path: sensors.latency_s, kind: choice, values: [0.001, 0.003, 0.005]}

Grid families, bisections and the Monte Carlo section may also set their own ``base``,
``duration_s`` and ``set``.

**Runner** (:func:`run_study`): a ``LocalCluster(n_workers=N, threads_per_worker=1,
processes=True)`` by default, or ``Client(address)`` for an existing scheduler.  Each run's
result (status, the study metrics, a small 20 Hz log) is written by the driver as
``DIR/runs/<run_id>.json``, atomically, as soon as it arrives; a run whose file exists is not
run again (``retry_errors`` reruns the failed ones).  A run that raises is recorded with its
exception and traceback; a run that kills its worker process (Dask's ``KilledWorker``) is
submitted again ``crash_retries`` times (it may only have shared the worker with the crash)
and then recorded with that message; neither stops the others.  A tqdm
bar shows runs done, failed and left.  At the end :func:`summarise_study` combines the results
into CSV tables and figures in ``DIR`` (see its docstring).

Run ids are ``<group>-<mode>-<params>-<hash>``, the hash over the base scenario, the settings,
the duration and the seed, so the same spec gives the same ids and re-running resumes.  Each
record also carries :func:`code_fingerprint` (this package's source, its models and Drake's
version): resuming into a folder whose runs of the study were made by other code is refused
(:class:`OtherCodeError`) unless ``rerun_stale`` runs them again, so one table never mixes two
versions of the controller.
"""

# No ``from __future__ import annotations``: pydrake's yaml_load_typed reads the spec
# dataclasses' field types at run time.
import collections
import csv
import dataclasses
import functools
import hashlib
import json
import math
import os
import re
import tempfile
import time
import traceback
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slopebal_drake.scenario import (
    ESTIMATOR_MODES,
    Scenario,
    ScenarioError,
    check_yaml_types,
    load_scenario,
    number_text_hint,
    one_line,
    read_named_yaml,
    validate,
)

STUDY_DIR = Path(__file__).resolve().parent / "studies"
GRAVITY = 9.81
LOG_PERIOD_S = 0.05  # the small log's sample period [s]
DISTRIBUTIONS = ("uniform", "normal", "choice")
#: Study metrics drawn as heatmaps for a two-axis grid family (and as curves for one axis).
GRID_METRICS = ("success", "waist_pitch_span_deg", "est_rms_error_deg")
#: ... and, for impact studies, the times back within 1 deg of the waist pitch before the
#: strike and of where it settled, and the sway's area about the latter (no band).
IMPACT_CURVES = ("recovery_time_s", "settling_time_s", "sway_iae_deg_s")
#: The curves drawn where the runs have them (records made before a metric existed lack it):
#: the impact's, and how far a foot slid on the board.
OPTIONAL_CURVES = (*IMPACT_CURVES, "max_foot_slip_m")
#: ``Axis.harder``: the axis is harder at larger values, or at smaller ones.
AXIS_HARDER = ("larger", "smaller")
#: Columns of ``runs.csv`` besides the parameters and metrics: no grid axis may take these names.
RUN_COLUMNS = ("run_id", "group", "mode", "status", "error", "wall_s")


class StudyError(ValueError):
    """A study spec field is missing, of the wrong type, or out of range."""


#: How long :func:`run_study` tries to reach a ``scheduler`` address before it gives up [s].
SCHEDULER_CONNECT_TIMEOUT_S = 10.0


class SchedulerError(StudyError):
    """The Dask scheduler address given to :func:`run_study` is malformed or unreachable."""


class OtherCodeError(StudyError):
    """The output folder given to :func:`run_study` holds runs of the study made by other code
    (:func:`other_code_runs`), and ``rerun_stale`` was not asked for."""


# --------------------------------------------------------------------------------------------
# The spec.
# --------------------------------------------------------------------------------------------
@dataclass
class Axis:
    """One axis of a grid: ``paths[k] = value * scales[k]`` for each value."""

    name: str = ""  # column name in the tables, e.g. pitch_p2p_deg
    values: list[float] = field(default_factory=list)
    paths: list[str] = field(default_factory=list)  # scenario paths or derived parameters
    scales: list[float] = field(default_factory=list)  # one per path; empty = all 1
    # Which way the axis gets harder, for the summary's held / fell reading: "larger" values
    # (amplitudes, speeds; the default) or "smaller" ones (a friction coefficient).
    harder: str = "larger"


@dataclass
class GridFamily:
    """Runs over the cartesian product of one or two axes, with fixed settings."""

    name: str = ""
    base: str = ""  # scenario name or path; empty = the study's
    duration_s: float | None = None  # None = the study's
    set: dict[str, float | str] = field(default_factory=dict)  # fixed settings, path: value
    axes: list[Axis] = field(default_factory=list)


@dataclass
class Bisection:
    """The largest ``parameter`` in ``[low, high]`` the robot survives, per mode."""

    name: str = ""
    parameter: str = ""  # a scenario path or a derived parameter (impact_speed_m_s)
    low: float = 0.0
    high: float = 1.0
    tolerance: float = 0.05  # stop when high - low <= tolerance
    max_iterations: int = 8  # midpoints evaluated at most (after low and high)
    base: str = ""
    duration_s: float | None = None
    set: dict[str, float | str] = field(default_factory=dict)


@dataclass
class Distribution:
    """A random parameter of a Monte Carlo study."""

    path: str = ""  # a scenario path or a derived parameter
    kind: str = "uniform"  # uniform [low, high] | normal (mean, std) | choice (values)
    low: float = 0.0
    high: float = 0.0
    mean: float = 0.0
    std: float = 0.0
    values: list[float] = field(default_factory=list)


@dataclass
class MonteCarlo:
    """``samples`` seeded draws of ``parameters`` (sample i: ``default_rng([seed, i])``)."""

    samples: int = 10
    seed: int = 0
    parameters: list[Distribution] = field(default_factory=list)
    vary_scenario_seed: bool = True  # scenario.seed = seed + i (sensor noise streams)
    base: str = ""
    duration_s: float | None = None
    set: dict[str, float | str] = field(default_factory=dict)


@dataclass
class StudySpec:
    """A parameter study: a base scenario, estimator modes and the runs to make."""

    name: str = "study"
    description: str = ""
    base: str = "experiment_II"  # shipped scenario name or a path (relative to the spec file)
    duration_s: float | None = None  # None = the base scenario's
    set: dict[str, float | str] = field(default_factory=dict)  # settings of every run
    estimator_modes: list[str] = field(default_factory=lambda: ["logic"])
    grid: list[GridFamily] = field(default_factory=list)
    bisection: list[Bisection] = field(default_factory=list)
    monte_carlo: MonteCarlo | None = None


@dataclass(frozen=True)
class RunSpec:
    """One simulation of a study (picklable; what a worker receives).

    Attributes:
        run_id: file-name-safe unique id.
        group: grid family, bisection or ``monte_carlo``.
        mode: estimator mode.
        params: ``(name, value)`` columns of the tables.
        settings: ``(path, value)`` applied to the base scenario, in order.
        base: scenario name or absolute path.
        duration_s: simulated seconds (None: the base's).
        seed: scenario seed (None: the base's).
    """

    run_id: str
    study: str
    group: str
    mode: str
    params: tuple
    settings: tuple
    base: str
    duration_s: float | None = None
    seed: int | None = None


# --------------------------------------------------------------------------------------------
# Loading and validation.
# --------------------------------------------------------------------------------------------
def builtin_studies() -> list[str]:
    """Names of the study specs that ship with the package."""
    return sorted(p.stem for p in STUDY_DIR.glob("*.yaml"))


def load_study(name_or_path: str | Path) -> StudySpec:
    """Load and validate a study spec from a shipped name (``envelope_ci``) or a YAML path.

    Relative ``base`` paths are resolved against the spec file's folder.

    Raises:
        StudyError: unknown name, missing file, unknown key, wrong type, or a value out of
            range; the message names the field.
    """
    path, data = read_named_yaml(name_or_path, STUDY_DIR, "study", builtin_studies, StudyError)
    try:
        return study_from_yaml_text(data, root=path.parent)
    except StudyError as e:
        raise StudyError(f"{path.name}: {e}") from None


def study_from_yaml_text(text: str, root: Path | str | None = None) -> StudySpec:
    """Like :func:`load_study`, from YAML text; relative bases resolve against ``root``."""
    from pydrake.common.yaml import yaml_load, yaml_load_typed

    try:
        raw = yaml_load(data=text) if text.strip() else {}
    except Exception as e:  # the YAML parser's own error types vary
        raise StudyError(f"not valid YAML: {one_line(e)}") from None
    if not isinstance(raw, dict):
        raise StudyError("a study must be a YAML mapping of field: value")
    check_yaml_types("", raw, StudySpec, StudyError)
    try:
        spec = yaml_load_typed(schema=StudySpec, data=text) if raw else StudySpec()
    except (RuntimeError, ValueError, TypeError, AssertionError) as e:
        raise StudyError(one_line(e)) from None
    root = Path(root) if root is not None else Path.cwd()
    for holder in (spec, *spec.grid, *spec.bisection,
                   *([spec.monte_carlo] if spec.monte_carlo else [])):
        holder.base = _resolve_base(holder.base, root) if holder.base else holder.base
    validate_study(spec)
    return spec


def _resolve_base(base: str, root: Path) -> str:
    if Path(base).suffix and not Path(base).is_absolute():
        return str((root / base).resolve())
    return base


def validate_study(spec: StudySpec) -> None:
    """Check every field; raise :class:`StudyError` naming the first bad one.

    Every run's scenario is also built once (without simulating) so that a setting that
    names no field, or gives a value out of the scenario's range, fails here, before any run.
    """
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", spec.name):
        raise StudyError(f"name must be letters, digits, '_', '-', '.' (got {spec.name!r})")
    if not spec.estimator_modes:
        raise StudyError("estimator_modes must list at least one mode")
    for i, mode in enumerate(spec.estimator_modes):
        if mode not in ESTIMATOR_MODES:
            raise StudyError(f"estimator_modes[{i}] must be one of {', '.join(ESTIMATOR_MODES)} "
                             f"(got {mode!r})")
    if len(set(spec.estimator_modes)) != len(spec.estimator_modes):
        raise StudyError("estimator_modes lists a mode twice")
    _check_duration("duration_s", spec.duration_s)
    if not (spec.grid or spec.bisection or spec.monte_carlo):
        raise StudyError("a study needs at least one of grid, bisection, monte_carlo")
    names = set()
    for kind, groups in (("grid", spec.grid), ("bisection", spec.bisection)):
        for i, g in enumerate(groups):
            prefix = f"{kind}[{i}]"
            if not re.fullmatch(r"[A-Za-z0-9_]+", g.name):
                raise StudyError(f"{prefix}.name must be letters, digits and '_' (got {g.name!r})")
            if g.name in names or g.name == "monte_carlo":
                raise StudyError(f"{prefix}.name {g.name!r} is used twice")
            names.add(g.name)
            _check_duration(f"{prefix}.duration_s", g.duration_s)
    for i, g in enumerate(spec.grid):
        prefix = f"grid[{i}]"
        if not 1 <= len(g.axes) <= 2:
            raise StudyError(f"{prefix}.axes must have 1 or 2 axes (got {len(g.axes)})")
        for j, a in enumerate(g.axes):
            ap = f"{prefix}.axes[{j}]"
            if not re.fullmatch(r"[A-Za-z0-9_]+", a.name):
                raise StudyError(f"{ap}.name must be letters, digits and '_' (got {a.name!r})")
            # The name is the axis' column in the tables: a second axis or a fixed column of
            # that name would overwrite its values there.
            if a.name in RUN_COLUMNS:
                raise StudyError(f"{ap}.name must not be one of {', '.join(RUN_COLUMNS)}, the "
                                 f"columns of runs.csv (got {a.name!r})")
            if any(a.name == other.name for other in g.axes[:j]):
                raise StudyError(f"{ap}.name {a.name!r} is used twice in {prefix}.axes: each "
                                 "axis needs its own name")
            if a.harder not in AXIS_HARDER:
                raise StudyError(f"{ap}.harder must be one of {', '.join(AXIS_HARDER)} (got "
                                 f"{a.harder!r})")
            if j > 0 and a.harder != "larger":  # the summary reads the first axis only
                raise StudyError(f"{ap}.harder: only a grid's first axis may set it (the "
                                 "summary reads the first axis's held / fell values)")
            if not a.values:
                raise StudyError(f"{ap}.values must list at least one value")
            if len(set(a.values)) != len(a.values):
                raise StudyError(f"{ap}.values lists a value twice")
            if not a.paths:
                raise StudyError(f"{ap}.paths must list at least one scenario path")
            if a.scales and len(a.scales) != len(a.paths):
                raise StudyError(f"{ap}.scales must have one entry per path "
                                 f"({len(a.paths)}), or be empty (got {len(a.scales)})")
            for v in (*a.values, *a.scales):
                _check_finite(f"{ap}", v)
    for i, b in enumerate(spec.bisection):
        prefix = f"bisection[{i}]"
        if not b.parameter:
            raise StudyError(f"{prefix}.parameter must name a scenario path or a derived "
                             f"parameter ({', '.join(DERIVED)})")
        for name in ("low", "high", "tolerance"):
            _check_finite(f"{prefix}.{name}", getattr(b, name))
        if not b.low < b.high:
            raise StudyError(f"{prefix}: low must be < high (got {b.low}, {b.high})")
        if not b.tolerance > 0:
            raise StudyError(f"{prefix}.tolerance must be > 0 (got {b.tolerance})")
        if not 0 <= b.max_iterations <= 30:
            raise StudyError(f"{prefix}.max_iterations must be in [0, 30] "
                             f"(got {b.max_iterations})")
        kind = _field_type(b.parameter)
        if kind in (int, bool):  # the midpoints are not whole numbers
            raise StudyError(
                f"{prefix}.parameter must name a number (float) field or a derived parameter "
                f"({', '.join(DERIVED)}): {b.parameter!r} is "
                f"{'an integer' if kind is int else 'a true/false'} field, and the bisection's "
                "midpoints are not whole numbers")
    mc = spec.monte_carlo
    if mc is not None:
        if not 1 <= mc.samples <= 100000:
            raise StudyError(f"monte_carlo.samples must be in [1, 100000] (got {mc.samples})")
        if mc.seed < 0:
            raise StudyError(f"monte_carlo.seed must be >= 0 (got {mc.seed})")
        _check_duration("monte_carlo.duration_s", mc.duration_s)
        if not mc.parameters:
            raise StudyError("monte_carlo.parameters must list at least one parameter")
        for i, d in enumerate(mc.parameters):
            prefix = f"monte_carlo.parameters[{i}]"
            if any(d.path == other.path for other in mc.parameters[:i]):
                raise StudyError(f"{prefix}.path {d.path!r} is given twice: each parameter may "
                                 "be drawn once (the later draw would replace the earlier)")
            if d.kind not in DISTRIBUTIONS:
                raise StudyError(f"{prefix}.kind must be one of {', '.join(DISTRIBUTIONS)} "
                                 f"(got {d.kind!r})")
            for name in ("low", "high", "mean", "std"):
                _check_finite(f"{prefix}.{name}", getattr(d, name))
            if d.kind == "uniform" and not d.low <= d.high:
                raise StudyError(f"{prefix}: low must be <= high (got {d.low}, {d.high})")
            if d.kind == "normal" and not d.std >= 0:
                raise StudyError(f"{prefix}.std must be >= 0 (got {d.std})")
            if d.kind == "choice" and not d.values:
                raise StudyError(f"{prefix}.values must list at least one value for choice")
    # Every run's scenario must build: this names a bad path or value before anything runs
    # (the first mode's runs: the others differ only in the mode).
    for run in expand_study(spec, include_bisection_bounds=True):
        if run.mode != spec.estimator_modes[0]:
            continue
        try:
            scenario_for_run(run)
        except ScenarioError as e:
            raise StudyError(f"{run.group} ({run.mode}, {_params_text(run.params)}): {e}") \
                from None


def _check_duration(path: str, value) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise StudyError(f"{path} must be > 0 s (got {value})")


def _check_finite(path: str, value) -> None:
    if not math.isfinite(value):
        raise StudyError(f"{path} must be finite (got {value})")


# --------------------------------------------------------------------------------------------
# Scenario paths and derived parameters.
# --------------------------------------------------------------------------------------------
_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


def _parse_path(path: str) -> list:
    tokens = []
    for part in path.split("."):
        m = _TOKEN.fullmatch(part)
        if not m:
            raise ScenarioError(f"setting {path!r}: not a scenario path like "
                                "board.pitch.sinusoids[0].amplitude_deg")
        tokens.append(m.group(1))
        tokens += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return tokens


def set_scenario_value(s: Scenario, path: str, value: float | str) -> None:
    """Set the scenario field at dotted ``path`` to ``value`` (in place).

    A list index equal to the list's length appends a default element (a default
    :class:`~slopebal_drake.scenario.Sinusoid`, for example); ``bool`` fields take 0 or 1,
    ``int`` fields whole numbers, ``str`` fields (``contact``, ``robot_variant``, ...) strings,
    whose allowed values the scenario's validation checks.  Raises :class:`ScenarioError`
    naming the path.
    """
    if path in DERIVED:
        if isinstance(value, str):
            raise ScenarioError(f"setting {path!r}: a derived parameter takes a number "
                                f"(got {value!r}{number_text_hint(value)})")
        DERIVED[path](s, value)
        return
    tokens = _parse_path(path)
    obj, hint = s, Scenario
    for k, tok in enumerate(tokens):
        last = k == len(tokens) - 1
        if isinstance(tok, str):
            if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
                raise ScenarioError(f"setting {path!r}: {tok!r} is not a field here")
            hints = typing.get_type_hints(type(obj))
            if tok not in hints:
                raise ScenarioError(f"setting {path!r}: unknown field {tok!r} of "
                                    f"{type(obj).__name__} (allowed: {', '.join(hints)})")
            hint = _strip_optional(hints[tok])
            if last:
                setattr(obj, tok, _coerce(path, value, hint))
                return
            child = getattr(obj, tok)
            if child is None:
                raise ScenarioError(f"setting {path!r}: {tok} is unset (None) in the base "
                                    "scenario; set it there first")
            obj = child
        else:
            if not isinstance(obj, list):
                raise ScenarioError(f"setting {path!r}: index [{tok}] of a non-list")
            item = typing.get_args(hint)[0] if typing.get_args(hint) else float
            if tok == len(obj):
                obj.append(item() if dataclasses.is_dataclass(item) else item(0))
            if not 0 <= tok < len(obj):
                raise ScenarioError(f"setting {path!r}: index [{tok}] out of range "
                                    f"(the list has {len(obj)} items)")
            hint = item
            if last:
                obj[tok] = _coerce(path, value, item)
                return
            obj = obj[tok]


def _field_type(path: str):
    """The type of the scenario field at ``path`` (``float``, ``int``, ``bool``, ``str``, ...);
    None for a derived parameter or a path that names no field (building the run's scenario
    then says why)."""
    if path in DERIVED:
        return None
    try:
        tokens = _parse_path(path)
    except ScenarioError:
        return None
    hint = Scenario
    for tok in tokens:
        hint = _strip_optional(hint)
        if isinstance(tok, str):
            if not (isinstance(hint, type) and dataclasses.is_dataclass(hint)):
                return None
            hints = typing.get_type_hints(hint)
            if tok not in hints:
                return None
            hint = hints[tok]
        else:
            if typing.get_origin(hint) is not list or not typing.get_args(hint):
                return None
            hint = typing.get_args(hint)[0]
    return _strip_optional(hint)


def _strip_optional(hint):
    args = typing.get_args(hint)
    if type(None) in args:
        return next(a for a in args if a is not type(None))
    return hint


def _coerce(path: str, value: float | str, hint):
    error = _container_error(path, value, hint)
    if error is not None:
        raise error
    if hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"setting {path!r}: a text field takes a string (got {value})")
        return value
    if hint is bool:
        if isinstance(value, str) or value not in (0, 1):
            raise ScenarioError(f"setting {path!r}: a true/false field takes 0 or 1 "
                                f"(got {value!r})")
        return bool(value)
    if isinstance(value, str):
        raise ScenarioError(f"setting {path!r}: a number field (got the string {value!r}"
                            f"{number_text_hint(value)})")
    if not math.isfinite(value):  # before round(): NaN and inf have no integer
        raise ScenarioError(f"setting {path!r}: must be a finite number (got {value})")
    if hint is int:
        if value != round(value):
            raise ScenarioError(f"setting {path!r}: an integer field (got {value})")
        return int(round(value))
    if hint is float:
        return float(value)
    raise ScenarioError(f"setting {path!r}: the field is neither a number nor a string "
                        f"(it is {hint})")


def _container_error(path: str, value: float | str, hint) -> ScenarioError | None:
    """The error for a ``--set`` that names a list or a section instead of one value in it,
    with a path that would work (None if ``hint`` is neither)."""
    text = f"{value:g}" if isinstance(value, float | int) else value
    if typing.get_origin(hint) is list and typing.get_args(hint):
        item = typing.get_args(hint)[0]
        example = f"{path}[0]"
        if dataclasses.is_dataclass(item):
            example += "." + _first_value_field(item)
        return ScenarioError(f"setting {path!r}: the field is a list: set one item at a time, "
                             f"e.g. {example}={text}")
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        names = list(typing.get_type_hints(hint))
        return ScenarioError(f"setting {path!r}: the field is a section ({hint.__name__}): "
                             f"set one of its fields, e.g. {path}.{_first_value_field(hint)}"
                             f"={text} (fields: {', '.join(names)})")
    return None


def _first_value_field(cls) -> str:
    """Dotted path to the first number, text or flag field of dataclass ``cls``, depth first."""
    for name, hint in typing.get_type_hints(cls).items():
        hint = _strip_optional(hint)
        if hint in (float, int, bool, str):
            return name
        if dataclasses.is_dataclass(hint) and isinstance(hint, type):
            return f"{name}.{_first_value_field(hint)}"
        if typing.get_origin(hint) is list and typing.get_args(hint):
            item = typing.get_args(hint)[0]
            return f"{name}[0]" + (f".{_first_value_field(item)}"
                                   if dataclasses.is_dataclass(item) else "")
    return next(iter(typing.get_type_hints(cls)))


def impact_speed(s: Scenario) -> float:
    """Speed [m/s] of the pendulum bob at the impact angle, released from rest (no friction):
    ``v = sqrt(2 g L (cos theta_impact - cos theta_release))``."""
    im = s.impact
    drop = math.cos(math.radians(im.impact_angle_deg)) - math.cos(
        math.radians(im.release_angle_deg))
    return math.sqrt(max(0.0, 2.0 * GRAVITY * im.length_m * drop))


def _set_impact_speed(s: Scenario, v: float) -> None:
    im = s.impact
    c = math.cos(math.radians(im.impact_angle_deg)) - v * v / (2.0 * GRAVITY * im.length_m)
    if not v > 0 or c < 0.0:
        top = math.sqrt(2 * GRAVITY * im.length_m * math.cos(math.radians(im.impact_angle_deg)))
        raise ScenarioError(f"impact_speed_m_s must be in (0, {top:.3f}] m/s for this pendulum "
                            f"(release at most 90 deg) (got {v})")
    im.release_angle_deg = math.degrees(math.acos(c))


def _set_K_s_error(axis: int):
    def apply(s: Scenario, e: float) -> None:
        from slopebal_drake.systems.discrete_admittance import K_S_IDENTIFIED

        if not -0.9 < e < 10:
            raise ScenarioError(f"K_s_error_{'xy'[axis]} must be in (-0.9, 10) (got {e})")
        nominal = list(K_S_IDENTIFIED[s.robot_variant])
        K_s = list(s.controller.K_s) if s.controller.K_s is not None else list(nominal)
        K_s[axis] = nominal[axis] * (1.0 + e)
        s.controller.K_s = K_s
    return apply


#: Derived parameters: name -> setter(scenario, value).
DERIVED: dict[str, Callable[[Scenario, float], None]] = {
    "impact_speed_m_s": _set_impact_speed,
    "K_s_error_x": _set_K_s_error(0),
    "K_s_error_y": _set_K_s_error(1),
}


def _base_scenario(base: str) -> Scenario:
    """A fresh copy of the base scenario (loaded once per process)."""
    import copy

    return copy.deepcopy(_load_base(base))


@functools.lru_cache(maxsize=32)
def _load_base(base: str) -> Scenario:
    return load_scenario(base)


#: The optional body (a scenario field with an ``enabled`` flag) a derived parameter sets.
_DERIVED_BODY = {"impact_speed_m_s": "impact"}


def apply_settings(s: Scenario, settings) -> None:
    """Set each ``(path, value)`` of ``settings`` with :func:`set_scenario_value` (in place):
    the fields in order, then the derived parameters (:data:`DERIVED`), whatever their place,
    so that ``impact_speed_m_s`` sets the release angle for the pendulum's final length and
    ``K_s_error_*`` scale the final variant's ``K_s``.

    Settings the run would ignore are refused: one of a section with an ``enabled`` flag
    (the pendulum and the bottle: ``impact.*``, ``bottle.*``, ``impact_speed_m_s``; the
    controller's ``controller.sag_compensation.*``) when that section ends up disabled, and
    ``controller.estimator_mode`` when ``compare_estimator_modes`` lists the modes to run.
    Raises :class:`ScenarioError`."""
    settings = list(settings)
    for path, value in ([(p, v) for p, v in settings if p not in DERIVED]
                        + [(p, v) for p, v in settings if p in DERIVED]):
        set_scenario_value(s, path, value)
    if s.compare_estimator_modes and any(p == "controller.estimator_mode" for p, _ in settings):
        raise ScenarioError(
            "setting 'controller.estimator_mode': this scenario runs each mode of "
            f"compare_estimator_modes ({', '.join(s.compare_estimator_modes)}), so the run would "
            "ignore it; set compare_estimator_modes[0] (and [1], ...) instead")
    for path, _ in settings:
        parts = _DERIVED_BODY.get(path, path).split(".")
        obj = s
        for depth in range(1, len(parts) + 1):
            # an optional part (a body, a controller option) is a section with an enabled flag
            obj = getattr(obj, parts[depth - 1], None)
            name = ".".join(parts[:depth])
            if hasattr(obj, "enabled") and path != f"{name}.enabled" and not obj.enabled:
                raise ScenarioError(f"setting {path!r}: this scenario has no {name} "
                                    f"({name}.enabled is false), so the run would ignore it; "
                                    f"set {name}.enabled=1 too")


def scenario_for_run(run: RunSpec) -> Scenario:
    """The validated scenario of one run: the base, its settings (:func:`apply_settings`), the
    mode, the duration and the seed."""
    s = _base_scenario(run.base)
    for path, _ in run.settings:  # each run's mode is one of estimator_modes, set below
        if path == "controller.estimator_mode" or path.split("[")[0] == "compare_estimator_modes":
            raise ScenarioError(f"setting {path!r}: a study runs each mode of its "
                                "estimator_modes instead; list the modes there")
    apply_settings(s, run.settings)
    s.compare_estimator_modes = []
    s.controller.estimator_mode = run.mode
    if run.duration_s is not None:
        s.duration_s = run.duration_s
    if run.seed is not None:
        s.seed = run.seed
    s.name = f"{run.study}_{run.run_id}"[:120]
    validate(s)
    return s


# --------------------------------------------------------------------------------------------
# Expansion.
# --------------------------------------------------------------------------------------------
def _fmt(v: float) -> str:
    return f"{v:.6g}"


def _setting_value(v: float | str) -> float | str:
    """A setting's value as a run stores it: a number as a float, a string as it is (the
    run id's hash over numbers is the same as before strings were allowed)."""
    return v if isinstance(v, str) else float(v)


def _params_text(params) -> str:
    return ", ".join(f"{k}={_fmt(v)}" for k, v in params) or "-"


def make_run(spec: StudySpec, group: str, mode: str, params: list, settings: list,
             base: str, duration_s: float | None, seed: int | None = None) -> RunSpec:
    """A :class:`RunSpec` with its deterministic id."""
    base = base or spec.base
    duration_s = duration_s if duration_s is not None else spec.duration_s
    settings = [(p, _setting_value(v)) for p, v in [*spec.set.items(), *settings]]
    key = json.dumps([Path(base).name if Path(base).suffix else base,
                      [[p, v] for p, v in settings], duration_s, seed, mode])
    digest = hashlib.sha1(key.encode()).hexdigest()[:8]
    readable = "_".join(f"{k}={_fmt(v)}" for k, v in params)
    readable = re.sub(r"[^A-Za-z0-9_.=+-]", "", readable)[:80]
    run_id = f"{group}-{mode}-{readable}-{digest}" if readable else f"{group}-{mode}-{digest}"
    return RunSpec(run_id=run_id, study=spec.name, group=group, mode=mode,
                   params=tuple((k, float(v)) for k, v in params),
                   settings=tuple(settings), base=base,
                   duration_s=duration_s, seed=seed)


def grid_runs(spec: StudySpec, family: GridFamily) -> list[RunSpec]:
    """The runs of one grid family, for every mode (mode-major, then axis values)."""
    import itertools

    runs = []
    for mode in spec.estimator_modes:
        for combo in itertools.product(*[a.values for a in family.axes]):
            params, settings = [], list(family.set.items())
            for axis, value in zip(family.axes, combo, strict=True):
                params.append((axis.name, value))
                scales = axis.scales or [1.0] * len(axis.paths)
                settings += [(p, value * k) for p, k in zip(axis.paths, scales, strict=True)]
            runs.append(make_run(spec, family.name, mode, params, settings, family.base,
                                 family.duration_s))
    return runs


def monte_carlo_draws(mc: MonteCarlo) -> list[list[tuple[str, float]]]:
    """The parameter values of every sample: sample ``i`` from ``default_rng([seed, i])``."""
    draws = []
    for i in range(mc.samples):
        rng = np.random.default_rng([mc.seed, i])
        values = []
        for d in mc.parameters:
            if d.kind == "uniform":
                v = float(rng.uniform(d.low, d.high))
            elif d.kind == "normal":
                v = float(rng.normal(d.mean, d.std))
            else:
                v = float(d.values[int(rng.integers(len(d.values)))])
            values.append((d.path, v))
        draws.append(values)
    return draws


def monte_carlo_runs(spec: StudySpec) -> list[RunSpec]:
    """The Monte Carlo runs, for every mode."""
    mc = spec.monte_carlo
    runs = []
    for mode in spec.estimator_modes:
        for i, values in enumerate(monte_carlo_draws(mc)):
            params = [("sample", i), *values]
            seed = mc.seed + i if mc.vary_scenario_seed else None
            run = make_run(spec, "monte_carlo", mode, [("sample", i)], [*mc.set.items(), *values],
                           mc.base, mc.duration_s, seed)
            runs.append(dataclasses.replace(run, params=tuple((k, float(v)) for k, v in params)))
    return runs


def bisection_run(spec: StudySpec, b: Bisection, mode: str, value: float) -> RunSpec:
    """The run of bisection ``b`` for ``mode`` at ``parameter = value``."""
    return make_run(spec, b.name, mode, [(b.parameter, value)],
                    [*b.set.items(), (b.parameter, value)], b.base, b.duration_s)


def expand_study(spec: StudySpec, include_bisection_bounds: bool = False) -> list[RunSpec]:
    """Every run known before any result: grid and Monte Carlo runs (and, with
    ``include_bisection_bounds``, each bisection's two bracket runs)."""
    runs = [r for family in spec.grid for r in grid_runs(spec, family)]
    if spec.monte_carlo is not None:
        runs += monte_carlo_runs(spec)
    if include_bisection_bounds:
        runs += [bisection_run(spec, b, mode, v) for b in spec.bisection
                 for mode in spec.estimator_modes for v in (b.low, b.high)]
    return runs


class Bisector:
    """The bisection of one (bisection, mode): which values to run next, and the threshold.

    First both bracket ends ``low`` and ``high`` are run.  If ``low`` fails the threshold is
    below the bracket (``threshold`` None); if ``high`` survives it is at least ``high``.
    Otherwise midpoints are run until ``hi - lo <= tolerance`` or ``max_iterations`` midpoints:
    ``threshold`` is then the largest value survived (``lo``), the first failure ``hi``.
    """

    def __init__(self, b: Bisection):
        self.b = b
        self.lo, self.hi = b.low, b.high
        self.outcomes: dict[float, bool] = {}
        self.iterations = 0
        self.status = "running"  # running | done | below_range | above_range

    def next_values(self) -> list[float]:
        """Values still to run (empty when done, or while waiting for pending ones)."""
        if self.status != "running":
            return []
        ends = [v for v in (self.b.low, self.b.high) if v not in self.outcomes]
        if ends:
            return ends
        mid = 0.5 * (self.lo + self.hi)
        return [] if mid in self.outcomes else [mid]

    def record(self, value: float, survived: bool) -> None:
        """Take the outcome of the run at ``value``."""
        self.outcomes[value] = survived
        b = self.b
        if value not in (b.low, b.high):
            self.iterations += 1
            if survived:
                self.lo = value
            else:
                self.hi = value
        if b.low in self.outcomes and b.high in self.outcomes:
            if not self.outcomes[b.low]:
                self.status = "below_range"
            elif self.outcomes[b.high]:
                self.status = "above_range"
            elif self.hi - self.lo <= b.tolerance or self.iterations >= b.max_iterations:
                self.status = "done"

    @property
    def threshold(self) -> float | None:
        """The largest value survived (None if even ``low`` failed)."""
        if self.status == "below_range":
            return None
        if self.status == "above_range":
            return self.b.high
        return self.lo


# --------------------------------------------------------------------------------------------
# One run (on a worker).
# --------------------------------------------------------------------------------------------
def execute_run(run: RunSpec) -> dict:
    """Simulate one run and return ``{"metrics": {...}, "log": {...}}`` (the default run
    function; runs on a worker).  Uses :func:`slopebal_drake.experiments.run_scenario` in a
    temporary folder, without plots."""
    from slopebal_drake.experiments import experiment_kind, run_scenario

    s = scenario_for_run(run)
    with tempfile.TemporaryDirectory(prefix="slopebal_run_") as tmp:
        data = run_scenario(s, tmp, progress=False, plots=False)
        with np.load(Path(tmp) / f"logs_{run.mode}.npz") as z:
            logs = {k: z[k] for k in z.files}
    return {"metrics": study_metrics(s, experiment_kind(s), data, logs),
            "log": small_log(logs)}


def _window_start(s: Scenario, kind: str) -> float:
    from slopebal_drake.experiments import metrics_window_start

    return s.impact.release_time_s if kind == "impact" else metrics_window_start(s)


def _simulated_s(data: dict, t: np.ndarray) -> float:
    """The run's simulated time [s] from ``metrics.json`` (one mode per study run); the last
    log sample's time for a record without it."""
    sim = data.get("simulated_s")
    if isinstance(sim, dict) and len(sim) == 1:
        return float(next(iter(sim.values())))
    return float(t[-1]) if t.size else 0.0


def study_metrics(s: Scenario, kind: str, data: dict, logs: dict) -> dict:
    """The numbers a study tabulates, from a run's ``metrics.json`` content and logs.

    ``success`` (not fallen, no solver error), ``fell``, ``fall_time_s``, ``solver_error``;
    over the metrics window (after the board's ramp-in; after the release for an impact; the
    whole log if the run ended before it): ``waist_pitch_range_deg`` / ``_span_deg``,
    ``waist_roll_span_deg``, ``est_rms_error_deg`` and ``est_max_error_deg`` (filtered estimate
    vs the true board angles, both axes), ``est_rms_error_xy_deg``; ``board_peak_deg``;
    ``cop_x_range_m``, the range of the F/T COP along B's x axis (as Experiment II reports it);
    ``max_foot_slip_m`` (how far a foot slid on the board, the whole run); the
    impact's ``impact_speed_m_s``, ``recovery_time_s``, ``settling_time_s``,
    ``sway_iae_deg_s``, ``final_waist_pitch_offset_deg``,
    ``strike_impulse_n_s``, ``bob_lean_force_n`` and ``max_alpha_est_error_deg``;
    ``ik_failures``, the controller ticks on which the COM IK failed and held its last
    solution (a run can stand with it failing on every tick: a passive stand, not balance
    control; docs/studies.md, the envelope); and ``realtime_factor``, ``simulated_s``.
    """
    from slopebal_drake.metrics import max_foot_slip, value_range

    t = logs["t"]
    deg = 180.0 / math.pi
    errors = data.get("errors") or {}
    out = {
        "success": bool(not data["fell"] and not errors),
        "fell": bool(data["fell"]),
        "fall_time_s": data.get("fall_time_s"),
        "solver_error": next(iter(errors.values()), None),
        # The simulator's end time (to the end, or the fall), not the last log sample's.
        "simulated_s": _simulated_s(data, t),
        "realtime_factor": data.get("realtime_factor"),
        "ik_failures": (data.get("variants", {}).get(s.controller.estimator_mode, {})
                        if kind == "impact" else data).get("ik_failures"),
    }
    if t.size:
        w = t >= _window_start(s, kind)
        if not w.any():
            w = np.ones_like(t, bool)
        pitch, roll = logs["pelvis_rpy"][1][w] * deg, logs["pelvis_rpy"][0][w] * deg
        err = (logs["alpha_filter"][:, w] - logs["board_angles"][:, w]) * deg
        rms_xy = np.sqrt(np.mean(err ** 2, axis=1))
        out.update({
            "waist_pitch_range_deg": [float(pitch.min()), float(pitch.max())],
            "waist_pitch_span_deg": float(pitch.max() - pitch.min()),
            "waist_roll_span_deg": float(roll.max() - roll.min()),
            "est_rms_error_deg": float(np.sqrt(np.mean(err ** 2))),
            "est_rms_error_xy_deg": [float(v) for v in rms_xy],
            "est_max_error_deg": float(np.max(np.abs(err))),
            "board_peak_deg": float(np.max(np.abs(logs["board_angles"])) * deg),
            "cop_x_range_m": value_range(logs["p_cop"][0][w]),
            "max_foot_slip_m": max_foot_slip(logs),
        })
    if kind == "impact":
        v = data.get("variants", {}).get(s.controller.estimator_mode, {})
        out["impact_speed_m_s"] = impact_speed(s)
        for key in (*IMPACT_CURVES, "final_waist_pitch_offset_deg", "strike_impulse_n_s",
                    "bob_lean_force_n", "max_alpha_est_error_deg", "reached_impact"):
            out[key] = v.get(key)
    return out


SMALL_LOG_CHANNELS = {
    "board_angles_deg": ("board_angles", slice(0, 2)),
    "alpha_filter_deg": ("alpha_filter", slice(0, 2)),
    "waist_rp_deg": ("pelvis_rpy", slice(0, 2)),
}


def small_log(logs: dict, period: float = LOG_PERIOD_S) -> dict:
    """The run's main channels at ``period`` (board angles, filtered estimate, waist roll and
    pitch in deg; F/T COP in m), as lists, for the run's result file."""
    t = np.asarray(logs["t"])
    if not t.size:
        return {"t": []}
    step = max(1, int(round(period / max(np.median(np.diff(t)), 1e-9)))) if t.size > 1 else 1
    idx = np.arange(0, t.size, step)
    out = {"t": np.round(t[idx], 6).tolist()}
    for name, (channel, rows) in SMALL_LOG_CHANNELS.items():
        out[name] = np.round(logs[channel][rows][:, idx] * 180.0 / math.pi, 4).tolist()
    out["p_cop_m"] = np.round(logs["p_cop"][:, idx], 5).tolist()
    return out


def _run_on_worker(run: RunSpec, run_fn: Callable[[RunSpec], dict]) -> dict:
    """Call ``run_fn(run)`` and wrap its outcome; an exception becomes an error record."""
    import socket

    start = time.perf_counter()
    record = {"run_id": run.run_id, "worker": f"{socket.gethostname()}:{os.getpid()}"}
    try:
        result = run_fn(run)
        record.update(status="ok", metrics=result.get("metrics", {}), log=result.get("log", {}),
                      error=None)
    except Exception as e:  # a run that raises is recorded, never propagated
        record.update(status="error", metrics={}, log={},
                      error=f"{type(e).__name__}: {one_line(e)}"[:2000],
                      traceback=traceback.format_exc()[-4000:])
    record["wall_s"] = time.perf_counter() - start
    return record


# --------------------------------------------------------------------------------------------
# The runner.
# --------------------------------------------------------------------------------------------
def run_path(out_dir: Path, run_id: str) -> Path:
    """Where a run's result file is."""
    return Path(out_dir) / "runs" / f"{run_id}.json"


def load_results(out_dir: Path | str) -> dict[str, dict]:
    """Every run result in ``out_dir/runs``, by run id (unreadable files are skipped)."""
    results = {}
    for path in sorted((Path(out_dir) / "runs").glob("*.json")):
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        results[rec.get("run_id", path.stem)] = rec
    return results


#: Where ``rerun_stale`` moves the run files of other code (inside ``DIR/runs``).
OTHER_CODE_DIR = "other_code"


@functools.cache
def code_fingerprint() -> str:
    """A short hash of what decides a run's numbers besides its spec: every ``.py`` and
    ``.yaml`` file of this package, the model files, and the installed Drake's version.

    Run ids hash the settings only, so that a study resumes; this tells a resumed folder's
    runs made by other code apart (see :func:`run_study`).
    """
    from importlib import metadata

    from slopebal_drake.paths import models_dir

    h = hashlib.sha256()
    package = Path(__file__).resolve().parent
    files = [(f"slopebal_drake/{p.relative_to(package).as_posix()}", p)
             for p in package.rglob("*") if p.suffix in (".py", ".yaml")
             and "__pycache__" not in p.parts]
    models = models_dir()
    files += [(f"models/{p.name}", p) for p in models.iterdir()
              if p.suffix in (".urdf", ".sdf", ".xml")]
    for name, path in sorted(files):
        h.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    try:
        drake = metadata.version("drake")
    except metadata.PackageNotFoundError:  # a source build of Drake: no wheel metadata
        import pydrake

        drake = getattr(pydrake, "__version__", "unknown")
    h.update(f"drake {drake}".encode())
    return h.hexdigest()[:12]


def _record_of(run: RunSpec, rec: dict) -> dict:
    return {"run_id": run.run_id, "study": run.study, "group": run.group, "mode": run.mode,
            "params": dict(run.params), "settings": [list(x) for x in run.settings],
            "base": Path(run.base).name if Path(run.base).suffix else run.base,
            "duration_s": run.duration_s, "seed": run.seed, "code": code_fingerprint(),
            **rec}


def other_code_runs(spec: StudySpec, out_dir: Path | str) -> list[str]:
    """Run ids recorded in ``out_dir`` for ``spec``'s study by code other than this one's
    (a different :func:`code_fingerprint`, or none: made before records carried it)."""
    here = code_fingerprint()
    return sorted(rid for rid, rec in load_results(out_dir).items()
                  if rec.get("study") == spec.name and rec.get("code") != here)


@dataclass
class StudyOutcome:
    """What :func:`run_study` did.

    Attributes:
        out_dir: the output folder.
        ran: run ids executed now; skipped: already finished before; failed: ids recorded as
        errors now; tables: the CSV and figure paths written.
    """

    out_dir: Path
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    tables: list[Path] = field(default_factory=list)
    wall_s: float = 0.0


def _is_done(rec: dict | None, retry_errors: bool) -> bool:
    return rec is not None and (rec.get("status") == "ok" or not retry_errors)


def run_study(spec: StudySpec, out_dir: Path | str, *, workers: int = 2,
              scheduler: str | None = None, progress: bool = True,
              run_fn: Callable[[RunSpec], dict] | None = None, retry_errors: bool = False,
              crash_retries: int = 1, summarise: bool = True,
              connect_timeout_s: float | None = None,
              rerun_stale: bool = False) -> StudyOutcome:
    """Run every run of ``spec`` not yet finished in ``out_dir`` on Dask, then summarise.

    Args:
        spec: a validated :class:`StudySpec`.
        out_dir: output folder (``runs/`` holds one JSON file per run).
        workers: local worker processes (ignored with ``scheduler``).
        scheduler: address of an existing Dask scheduler (``tcp://host:8786``); its workers
            need this package installed, and the driver writes the results.
        progress: show the tqdm bar (done / failed / left).
        run_fn: the function a worker calls with a :class:`RunSpec` (default
            :func:`execute_run`); it must be importable by the workers (tests inject faults
            with it).
        retry_errors: also rerun the runs recorded as errors.
        crash_retries: how many times a run whose worker died is submitted again before it
            is recorded as an error (a run that kills its worker is recorded after
            ``1 + crash_retries`` deaths; the others on that worker are re-run).
        summarise: write the tables and figures at the end (:func:`summarise_study`).
        connect_timeout_s: how long to try to reach ``scheduler`` [s]; None:
            :data:`SCHEDULER_CONNECT_TIMEOUT_S` (Dask's own default is 30 s).  The connection
            is made before anything is written: an address that cannot be reached raises
            :class:`SchedulerError` and leaves ``out_dir`` as it was.
        rerun_stale: run again the runs of this study that ``out_dir`` holds from other code
            (:func:`other_code_runs`); their files are moved to ``runs/other_code/``, out of
            the tables.  Without it such a folder raises :class:`OtherCodeError` before
            anything is written or run.

    The local workers are started with ``multiprocessing``'s spawn method: a script that calls
    this must do so under ``if __name__ == "__main__":`` (the CLI and notebooks need nothing).
    """
    import dask
    from distributed import Client

    out_dir = Path(out_dir)
    stale = other_code_runs(spec, out_dir)
    if stale and not rerun_stale:
        raise OtherCodeError(
            f"{out_dir} holds {len(stale)} run(s) of study {spec.name!r} made by other code "
            f"(this code's fingerprint is {code_fingerprint()}); resuming would mix them with "
            "this code's results: use a new output folder, or rerun them (--rerun-stale)")
    # Reach the scheduler first, so that a wrong address fails before anything is written.
    client = None
    if scheduler:
        with dask.config.set(_dask_config()):
            try:
                timeout = (SCHEDULER_CONNECT_TIMEOUT_S if connect_timeout_s is None
                           else connect_timeout_s)
                client = Client(scheduler, timeout=f"{timeout}s")
            # Unreachable (OSError), not an address (ValueError, TypeError), or distributed's
            # own client failing to start: its IO loop thread not up within 10 s raises a bare
            # AssertionError (seen once in a full test run on a loaded machine).  Any of them
            # means no scheduler to run on, and the user gets one line, not a traceback.
            except Exception as e:
                reason = one_line(e) or type(e).__name__
                raise SchedulerError(f"cannot connect to the Dask scheduler at {scheduler!r} "
                                     f"({reason})") from None
    try:
        return _run_study(spec, out_dir, client, workers, progress,
                          execute_run if run_fn is None else run_fn, retry_errors,
                          crash_retries, summarise, set(stale))
    finally:
        if client is not None:
            client.close()


#: Where a local cluster's scheduler serves its HTTP routes: a free port on this host only.
LOCAL_DASHBOARD_ADDRESS = "127.0.0.1:0"


def _dask_config() -> dict:
    """The Dask settings of a study (the driver's and, through the nannies, the workers')."""
    # A dead worker fails its tasks at once (no silent re-tries by the scheduler): the driver
    # re-submits such a run itself, up to crash_retries times, and records it after that.
    # Dask's statistical profiler samples each worker's stack every 10 ms from a second thread,
    # taking the GIL and a share of the core the run needs: off (the nannies pass this config
    # on to the worker processes).
    return {"distributed.scheduler.allowed-failures": 0,
            "distributed.scheduler.worker-saturation": 1.0,
            "distributed.worker.profile.enabled": False}


def _run_study(spec: StudySpec, out_dir: Path, scheduler_client, workers: int, progress: bool,
               run_fn: Callable[[RunSpec], dict], retry_errors: bool, crash_retries: int,
               summarise: bool, stale: set[str]) -> StudyOutcome:
    """:func:`run_study` once the scheduler (if any) is reached: ``scheduler_client`` is its
    ``Client``, or None for a local cluster of ``workers`` processes (closed here); the
    ``stale`` run ids are run again."""
    import dask
    from distributed import Client, KilledWorker, LocalCluster, as_completed
    from tqdm.auto import tqdm

    from slopebal_drake.experiments import write_json

    (out_dir / "runs").mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "study.json", dataclasses.asdict(spec))
    start = time.perf_counter()
    outcome = StudyOutcome(out_dir)
    if stale:  # out of the tables (a bisection may not revisit their values), kept on disk
        aside = out_dir / "runs" / OTHER_CODE_DIR
        aside.mkdir(exist_ok=True)
        for run_id in stale:
            path = run_path(out_dir, run_id)
            if path.is_file():  # the driver names every run file after its id
                path.replace(aside / path.name)
    existing = load_results(out_dir)
    static = expand_study(spec)
    bisectors = {(b.name, mode): Bisector(b) for b in spec.bisection
                 for mode in spec.estimator_modes}
    bis_of = {b.name: b for b in spec.bisection}
    runs_by_id: dict[str, RunSpec] = {}
    value_of: dict[str, tuple] = {}  # bisection run id -> (bisector key, value)

    def done_value(key, value):
        run = bisection_run(spec, bis_of[key[0]], key[1], value)
        rec = existing.get(run.run_id)
        return run, rec

    config = _dask_config()
    counts = {"done": 0, "failed": 0}
    deaths: dict[str, int] = {}
    state: dict = {}
    queue: collections.deque[RunSpec] = collections.deque()
    for run in static:
        runs_by_id[run.run_id] = run
        if _is_done(existing.get(run.run_id), retry_errors):
            outcome.skipped.append(run.run_id)
        else:
            queue.append(run)
    bar = tqdm(total=len(queue), disable=not progress, unit="run",
               desc=f"{spec.name}", dynamic_ncols=True)
    in_flight: set[str] = set()

    def show():
        bar.set_postfix(done=counts["done"], failed=counts["failed"],
                        left=bar.total - bar.n, refresh=True)

    def fill():
        """Keep one run per worker thread in flight: a worker never holds a second
        run that a crash of the first would take down with it."""
        capacity = max(1, sum(state["client"].nthreads().values()))
        while queue and len(in_flight) < capacity:
            run = queue.popleft()
            runs_by_id[run.run_id] = run
            in_flight.add(run.run_id)
            futures.add(state["client"].submit(_run_on_worker, run, run_fn,
                                               key=run.run_id, pure=False))

    def advance_bisections():
        """Feed finished bisection values, queue what the bisectors ask for next."""
        progressed = True
        while progressed:
            progressed = False
            for key, bis in bisectors.items():
                for value in bis.next_values():
                    run, rec = done_value(key, value)
                    if run.run_id in value_of:
                        continue  # queued or running
                    if _is_done(rec, retry_errors):
                        bis.record(value, _survived(rec))
                        outcome.skipped.append(run.run_id)
                        runs_by_id[run.run_id] = run
                        progressed = True
                    else:
                        value_of[run.run_id] = (key, value)
                        queue.append(run)
                        bar.total += 1

    advance_bisections()
    if not queue:  # nothing to run: no cluster
        bar.close()
        outcome.wall_s = time.perf_counter() - start
        if summarise:
            outcome.tables = summarise_study(spec, out_dir)
        return outcome
    with dask.config.set(config):
        cluster = None
        if scheduler_client is not None:
            client = scheduler_client
        else:
            # dashboard_address=None does not turn the scheduler's HTTP server off: it takes
            # Dask's default :8787, so a second study, or the user's own dashboard, made
            # distributed warn "Port 8787 is already in use".  Any free port, local only.
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=LOCAL_DASHBOARD_ADDRESS, silence_logs=50)
            client = Client(cluster)
        state["client"] = client
        futures = as_completed()  # filled by fill()
        try:
            fill()
            show()
            while in_flight:
                future = next(futures)
                run = runs_by_id[future.key]
                in_flight.discard(run.run_id)
                try:
                    rec = future.result()
                except KilledWorker as e:
                    deaths[run.run_id] = deaths.get(run.run_id, 0) + 1
                    if deaths[run.run_id] <= crash_retries:
                        queue.appendleft(run)  # maybe it only shared a worker with a crash
                        future.release()
                        fill()
                        continue
                    rec = {"run_id": run.run_id, "status": "error", "metrics": {}, "log": {},
                           "error": f"worker process died while running this run "
                                    f"({deaths[run.run_id]} times; KilledWorker: "
                                    f"{one_line(e)})"[:2000]}
                except Exception as e:  # scheduler-side failures: recorded, not fatal
                    rec = {"run_id": run.run_id, "status": "error", "metrics": {}, "log": {},
                           "error": f"{type(e).__name__}: {one_line(e)}"[:2000]}
                future.release()
                record = _record_of(run, rec)
                write_json(run_path(out_dir, run.run_id), record)
                existing[run.run_id] = record
                outcome.ran.append(run.run_id)
                if record["status"] == "ok":
                    counts["done"] += 1
                else:
                    counts["failed"] += 1
                    outcome.failed.append(run.run_id)
                bar.update(1)
                if run.run_id in value_of:
                    key, value = value_of[run.run_id]
                    bisectors[key].record(value, _survived(record))
                    advance_bisections()
                fill()
                show()
            bar.close()
        finally:
            if cluster is not None:  # a scheduler's client is closed by run_study
                client.close()
                cluster.close()
    outcome.wall_s = time.perf_counter() - start
    if summarise:
        outcome.tables = summarise_study(spec, out_dir)
    return outcome


def measure_speedup(spec: StudySpec, out_dir: Path | str, *, workers: tuple[int, ...] = (1, 2),
                    repeats: int = 1, progress: bool = False,
                    run_fn: Callable[[RunSpec], dict] | None = None) -> dict:
    """Wall time of the whole ``spec`` with each worker count, each into a fresh folder.

    Each timing is one :func:`run_study` call from a clean ``DIR/workers_<N>`` (removed first),
    cluster start-up and the workers' first model build included, tables not written.  With
    ``repeats`` > 1 the counts are timed in turn, ``repeats`` rounds of ``workers`` (1, 2, 1,
    2, ...): the timings of one round run back to back, so a change in the machine's speed
    (this VM's host varies from minute to minute) slows both sides of a round's ratio alike.
    The speed-up of ``N`` workers is, per round, ``wall(workers[0]) / wall(N)``, and the
    reported figure is the median over the rounds.  Measure on a quiet machine: other
    processes on the same cores change every figure (the load average is recorded).

    Returns (and writes to ``DIR/speedup.json``): ``study``, ``runs``, ``workers``,
    ``repeats``; keyed by the worker count as a string: ``wall_s`` (median over the rounds),
    ``speedup`` (median of the rounds' ratios), ``wall_s_repeats`` and ``speedup_repeats``
    (every round's), ``failed`` runs (summed over the rounds: a failed run makes the
    comparison meaningless) and ``run_wall_s_mean`` (one run's mean time inside its worker,
    median over the rounds: how much the workers slow each other); ``loadavg_start`` /
    ``loadavg_end``.  ``run_fn`` is passed to :func:`run_study` (default: the simulation).
    """
    import shutil

    from slopebal_drake.experiments import write_json

    if not workers or any(int(n) < 1 for n in workers):
        raise StudyError(f"workers must be counts >= 1 (got {list(workers)})")
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise StudyError(f"repeats must be an integer >= 1 (got {repeats!r})")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    keys = [str(n) for n in workers]
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    result = {"study": spec.name, "runs": len(expand_study(spec)), "workers": list(workers),
              "repeats": repeats, "wall_s": {}, "speedup": {},
              "wall_s_repeats": {k: [] for k in keys}, "speedup_repeats": {k: [] for k in keys},
              "failed": dict.fromkeys(keys, 0), "run_wall_s_mean": {},
              "loadavg_start": None if load is None else list(load)}
    run_means: dict[str, list[float]] = {k: [] for k in keys}
    for _ in range(repeats):
        for n, k in zip(workers, keys, strict=True):
            folder = out_dir / f"workers_{n}"
            shutil.rmtree(folder, ignore_errors=True)
            outcome = run_study(spec, folder, workers=int(n), progress=progress,
                                summarise=False, run_fn=run_fn)
            result["wall_s_repeats"][k].append(outcome.wall_s)
            result["failed"][k] += len(outcome.failed)
            # Mean time of one run inside its worker: with more workers than free cores, or
            # processes slowing each other down (shared caches, memory bandwidth), this grows.
            walls = [r.get("wall_s") for r in load_results(folder).values()]
            walls = [w for w in walls if isinstance(w, (int, float))]
            if walls:
                run_means[k].append(float(np.mean(walls)))
        base = result["wall_s_repeats"][keys[0]][-1]
        for k in keys:
            result["speedup_repeats"][k].append(base / result["wall_s_repeats"][k][-1])
    for k in keys:
        result["wall_s"][k] = float(np.median(result["wall_s_repeats"][k]))
        result["speedup"][k] = float(np.median(result["speedup_repeats"][k]))
        result["run_wall_s_mean"][k] = float(np.median(run_means[k])) if run_means[k] else None
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    result["loadavg_end"] = None if load is None else list(load)
    write_json(out_dir / "speedup.json", result)
    return result


def _survived(rec: dict | None) -> bool:
    return bool(rec and rec.get("status") == "ok" and rec.get("metrics", {}).get("success"))


# --------------------------------------------------------------------------------------------
# Tables and figures.
# --------------------------------------------------------------------------------------------
def _scalar(v):
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, (int, float)) or v is None:
        return v
    if isinstance(v, list):
        return json.dumps(v)
    return str(v)


def _write_csv(path: Path, rows: list[dict]) -> Path:
    from slopebal_drake.experiments import _write_atomic

    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]

    def write(tmp):
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns)
            writer.writeheader()
            for row in rows:
                writer.writerow({k: _scalar(row.get(k)) for k in columns})
    _write_atomic(path, write)
    return path


def belongs_to(spec: StudySpec, rec: dict, static_ids: set[str] | None = None) -> bool:
    """True if the recorded run ``rec`` is a run of ``spec`` as it is now: its id is one of the
    spec's grid or Monte Carlo runs, or the id a bisection of the spec gives at the recorded
    value.  A record left in the folder by an earlier version of the spec (another duration,
    grid, base or setting: another id) is not.  ``static_ids``: the ids of
    ``expand_study(spec)``, if already computed."""
    if rec.get("study") != spec.name or rec.get("mode") not in spec.estimator_modes:
        return False
    if static_ids is None:
        static_ids = {r.run_id for r in expand_study(spec)}
    run_id = rec.get("run_id")
    if run_id in static_ids:
        return True
    for b in spec.bisection:
        value = rec.get("params", {}).get(b.parameter)
        if rec.get("group") == b.name and isinstance(value, (int, float)):
            return bisection_run(spec, b, rec["mode"], float(value)).run_id == run_id
    return False


def study_rows(spec: StudySpec, out_dir: Path | str) -> list[dict]:
    """One flat row per recorded run of ``spec`` (the content of ``runs.csv``).

    Only runs of the spec as it is now count (:func:`belongs_to`): re-running a changed spec
    into the same folder keeps the old results on disk (running the old spec again resumes
    them) but leaves them out of the tables; :func:`stale_runs` counts them.
    """
    results = load_results(out_dir)
    static_ids = {r.run_id for r in expand_study(spec)}
    rows = []
    for rec in results.values():
        if not belongs_to(spec, rec, static_ids):
            continue
        row = {"run_id": rec["run_id"], "group": rec["group"], "mode": rec["mode"],
               **rec.get("params", {}), "status": rec["status"]}
        for k, v in rec.get("metrics", {}).items():
            row.setdefault(k, v)  # a parameter's own column wins over a metric of that name
        row["error"] = rec.get("error")
        row["wall_s"] = rec.get("wall_s")
        rows.append(row)
    rows.sort(key=lambda r: (r["group"], spec.estimator_modes.index(r["mode"])
                             if r["mode"] in spec.estimator_modes else 99, r["run_id"]))
    return rows


def stale_runs(spec: StudySpec, out_dir: Path | str) -> list[str]:
    """Ids of the recorded runs in ``out_dir/runs`` that are not runs of ``spec`` as it is now
    (another study, or an earlier version of this one): left out of its tables."""
    static_ids = {r.run_id for r in expand_study(spec)}
    return [run_id for run_id, rec in load_results(out_dir).items()
            if not belongs_to(spec, rec, static_ids)]


def summarise_study(spec: StudySpec, out_dir: Path | str) -> list[Path]:
    """Combine the recorded runs into tables and figures in ``out_dir``; returns the paths.

    - ``runs.csv``: one row per run (parameters, status, every study metric, error);
    - grid family ``F`` with two axes: ``F_<metric>.png``, one heatmap per estimator mode side
      by side, for each of :data:`GRID_METRICS` and of :data:`OPTIONAL_CURVES` the runs
      have (``recovery_time_s``, ``settling_time_s``, ``sway_iae_deg_s``: impact studies;
      ``max_foot_slip_m``);
      with one axis: ``F_<metric>.png`` curves per mode; and
      ``F_summary.csv``: per mode the runs, successes and, for one axis, the largest value held
      with every smaller value held too (``largest_held``) and the values held above the first
      failure (``held_above_first_fall``, space-separated, empty for a single threshold), for
      two axes the largest first-axis value held at each second-axis value, plus
      ``F_largest_held.png`` (bars); for a first axis that is harder at smaller values
      (``harder: smaller``) the same read the other way: ``smallest_held``,
      ``held_below_first_fall``, ``F_smallest_held.png``;
    - bisections: ``thresholds.csv`` (per bisection and mode: threshold, bracket, runs, status)
      and ``thresholds.png`` (bars);
    - Monte Carlo: ``monte_carlo_summary.csv`` (per mode: runs, success rate, mean / std /
      5 / 50 / 95 % of each metric) and ``monte_carlo.png`` (success rate bars and box plots).
    """
    out_dir = Path(out_dir)
    rows = study_rows(spec, out_dir)
    paths = [_write_csv(out_dir / "runs.csv", rows)]
    for family in spec.grid:
        fam_rows = [r for r in rows if r["group"] == family.name]
        if fam_rows:
            paths += _summarise_grid(spec, family, fam_rows, out_dir)
    if spec.bisection:
        paths += write_thresholds(spec, bisection_summary(spec, rows), out_dir)
    mc_rows = [r for r in rows if r["group"] == "monte_carlo"]
    if spec.monte_carlo is not None and mc_rows:
        paths += _summarise_monte_carlo(spec, mc_rows, out_dir)
    return paths


def _metric(row: dict, name: str) -> float:
    v = row.get(name)
    if row.get("status") != "ok" or v is None:
        return math.nan
    return float(v)


def _cell_text(v: float) -> str:
    """A heatmap cell's number: one decimal from 1 up, else two significant digits (a foot
    slip of 0.004 m would read 0.0)."""
    return f"{v:.1f}" if abs(v) >= 1.0 else f"{v:.2g}"


def _easiest_first(values: list[float], harder: str = "larger") -> list[float]:
    return sorted(values, reverse=harder == "smaller")


def _hardest_held(values: list[float], success: dict, harder: str = "larger") -> float | None:
    """The hardest value such that it and every easier value succeeded (None if the easiest
    failed): the largest for an axis ``harder`` at larger values, else the smallest."""
    best = None
    for v in _easiest_first(values, harder):
        if not success.get(v, False):
            break
        best = v
    return best


def held_above_first_fall(values: list[float], success: dict,
                          harder: str = "larger") -> list[float]:
    """The values that succeeded although an easier one failed, from the easiest (empty when
    the outcome has one threshold: every value held up to a point and none after it).  For an
    axis ``harder`` at smaller values, "above" reads "below".

    ``largest_held`` reads a one-axis grid as a bisection would, so a value held past the
    first failure (a run that stands between falls) shows only here."""
    order = _easiest_first(values, harder)
    first = next((i for i, v in enumerate(order) if not success.get(v, False)), None)
    if first is None:
        return []
    return [v for v in order[first + 1:] if success.get(v, False)]


def held_columns(axis: Axis) -> tuple[str, str]:
    """The summary's two column stems for a first axis: (``largest_held``,
    ``held_above_first_fall``), or (``smallest_held``, ``held_below_first_fall``) for an axis
    that is harder at smaller values."""
    if axis.harder == "smaller":
        return "smallest_held", "held_below_first_fall"
    return "largest_held", "held_above_first_fall"


def _summarise_grid(spec, family: GridFamily, rows: list[dict], out_dir: Path) -> list[Path]:
    from slopebal_drake import plotting

    plt = plotting.plt
    modes = [m for m in spec.estimator_modes if any(r["mode"] == m for r in rows)]
    axes = family.axes
    paths = []
    summary = []
    for mode in modes:
        mrows = [r for r in rows if r["mode"] == mode]
        entry = {"family": family.name, "mode": mode, "runs": len(mrows),
                 "successes": sum(bool(r.get("success")) for r in mrows),
                 "errors": sum(r["status"] != "ok" for r in mrows)}
        a0, harder = axes[0].name, axes[0].harder
        held, past = held_columns(axes[0])
        if len(axes) == 1:
            success = {r[a0]: bool(r.get("success")) for r in mrows}
            entry[f"{held}_{a0}"] = _hardest_held(axes[0].values, success, harder)
            entry[past] = " ".join(
                _fmt(v) for v in held_above_first_fall(axes[0].values, success, harder))
        else:
            a1 = axes[1].name
            for v1 in axes[1].values:
                success = {r[a0]: bool(r.get("success")) for r in mrows if r[a1] == v1}
                entry[f"{held}_{a0}_at_{a1}={_fmt(v1)}"] = _hardest_held(
                    axes[0].values, success, harder)
        summary.append(entry)
    paths.append(_write_csv(out_dir / f"{family.name}_summary.csv", summary))

    metrics = list(GRID_METRICS)
    # The impact's curves have a gap where a run fell or stood without recovering.
    metrics += [m for m in OPTIONAL_CURVES if any(r.get(m) is not None for r in rows)]
    for metric in metrics:
        if len(axes) == 2:
            a0, a1 = axes[0], axes[1]
            fig, axs = plt.subplots(1, len(modes), figsize=(3.6 * len(modes) + 1.2, 4.0),
                                    squeeze=False, sharey=True, layout="constrained")
            values = [_metric(r, metric) for r in rows]
            finite = [v for v in values if math.isfinite(v)]
            vmin, vmax = (min(finite), max(finite)) if finite else (0.0, 1.0)
            if metric == "success":
                vmin, vmax = 0.0, 1.0
            image = None
            for k, mode in enumerate(modes):
                grid = np.full((len(a1.values), len(a0.values)), np.nan)
                for r in rows:
                    if r["mode"] == mode:
                        grid[a1.values.index(r[a1.name]), a0.values.index(r[a0.name])] = \
                            _metric(r, metric)
                ax = axs[0, k]
                image = ax.imshow(grid, origin="lower", aspect="auto", vmin=vmin, vmax=vmax,
                                  cmap="RdYlGn" if metric == "success" else "viridis")
                ax.set_xticks(range(len(a0.values)), [_fmt(v) for v in a0.values])
                ax.set_yticks(range(len(a1.values)), [_fmt(v) for v in a1.values])
                ax.set_xlabel(a0.name)
                ax.set_title(mode)
                for (i, j), v in np.ndenumerate(grid):
                    if math.isfinite(v):
                        ax.text(j, i, "ok" if metric == "success" and v else
                                ("fell" if metric == "success" else _cell_text(v)),
                                ha="center", va="center", fontsize=7)
            axs[0, 0].set_ylabel(a1.name)
            fig.colorbar(image, ax=axs[0, :].tolist(), shrink=0.9, label=metric)
            fig.suptitle(f"{spec.name} / {family.name}: {metric}")
        else:
            a0 = axes[0]
            fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
            for mode in modes:
                pts = sorted((r[a0.name], _metric(r, metric)) for r in rows if r["mode"] == mode)
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=mode)
            ax.set_xlabel(a0.name)
            ax.set_ylabel(metric)
            # Values spanning more than 20x (an estimate error of 0.01 deg beside a fall's 28,
            # a stuck stand's sway beside a recovery's) would flatten the small ones: log axis.
            shown = [v for line in ax.get_lines() for v in line.get_ydata()
                     if math.isfinite(v)]
            if shown and min(shown) > 0.0 and max(shown) > 20.0 * min(shown):
                ax.set_yscale("log")
            ax.legend(fontsize=8)
            ax.set_title(f"{spec.name} / {family.name}: {metric}")
        path = out_dir / f"{family.name}_{metric}.png"
        plotting.save(fig, path)
        paths.append(path)

    # Hardest value held, per mode (bars; one group per second-axis value).
    held, _ = held_columns(axes[0])
    word = held.split("_")[0]  # largest / smallest
    fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
    keys = [k for k in summary[0] if k.startswith(held)] if summary else []
    width = 0.8 / max(1, len(modes))
    for i, entry in enumerate(summary):
        # Nothing held draws no bar but says so: a bar at 0 would read as "held down to 0",
        # the best outcome, on an axis that is harder at smaller values.
        heights = [entry[k] if entry[k] is not None else math.nan for k in keys]
        x = np.arange(len(keys)) + i * width
        ax.bar(x, heights, width, label=entry["mode"])
        for xk, h in zip(x, heights, strict=True):
            if not math.isfinite(h):
                ax.text(xk, 0.0, "none\nheld", ha="center", va="bottom", fontsize=6)
    ax.set_xticks(np.arange(len(keys)) + width * (len(modes) - 1) / 2,
                  [k.replace(f"{held}_", "") for k in keys], rotation=20, fontsize=7)
    ax.set_ylabel(f"{word} {axes[0].name} held")
    ax.legend(fontsize=8)
    ax.set_title(f"{spec.name} / {family.name}: {word} {axes[0].name} held")
    path = out_dir / f"{family.name}_{held}.png"
    plotting.save(fig, path)
    paths.append(path)
    return paths


def bisection_summary(spec: StudySpec, rows: list[dict]) -> list[dict]:
    """Per bisection and mode: the threshold replayed from the recorded runs.

    The threshold is the largest value that succeeded (did not fall, no error).  Where the runs
    record ``recovery_time_s`` (Experiment I: back within 1 deg of the waist pitch before the
    impact), each entry also says whether the run at the threshold recovered
    (``threshold_recovery_time_s``, None if it stood without recovering) and the largest value
    among the bisection's runs that recovered (``largest_recovered``, with its
    ``largest_recovered_time_s``): a run can survive the fall criterion while it still rocks.
    """
    table = []
    for b in spec.bisection:
        for mode in spec.estimator_modes:
            bis = Bisector(b)
            mine = {r[b.parameter]: r for r in rows if r["group"] == b.name and r["mode"] == mode}
            outcomes = {v: (r.get("status") == "ok" and bool(r.get("success")))
                        for v, r in mine.items()}
            used = []  # the values the bisection walked, in order
            while True:
                todo = bis.next_values()
                if not todo or any(v not in outcomes for v in todo):
                    break
                for v in todo:
                    bis.record(v, outcomes[v])
                    used.append(v)
            entry = {"bisection": b.name, "mode": mode, "parameter": b.parameter,
                     "threshold": bis.threshold, "first_failure": (
                         bis.hi if bis.status == "done" else None),
                     "status": bis.status, "runs": len(used)}
            if any("recovery_time_s" in mine[v] for v in used):
                entry.update(_recovery_columns(mine, used, outcomes, bis.threshold))
            table.append(entry)
    return table


def _recovery_columns(runs: dict, used: list, outcomes: dict, threshold) -> dict:
    def recovery(v):
        value = runs[v].get("recovery_time_s")
        return None if value is None else float(value)

    recovered = [v for v in used if outcomes[v] and recovery(v) is not None]
    top = max(recovered) if recovered else None
    return {
        "threshold_recovery_time_s": recovery(threshold) if threshold in runs else None,
        "largest_recovered": top,
        "largest_recovered_time_s": recovery(top) if top is not None else None,
    }


def write_thresholds(spec: StudySpec, table: list[dict], out_dir: Path | str) -> list[Path]:
    """Write a :func:`bisection_summary` table as ``out_dir/thresholds.csv`` and draw it as
    ``out_dir/thresholds.png`` (one bar per bisection and mode); returns the two paths."""
    from slopebal_drake import plotting

    plt = plotting.plt
    out_dir = Path(out_dir)
    paths = [_write_csv(out_dir / "thresholds.csv", table)]
    labels = [f"{e['bisection']}\n{e['mode']}" for e in table]
    # About an inch per bar, more for long names (0.075 in per character of 8 pt text), so
    # that the two-line labels do not touch.
    longest = max((len(line) for label in labels for line in label.split("\n")), default=0)
    per_bar = max(0.95, 0.075 * longest)
    fig, ax = plt.subplots(figsize=(max(6.5, 1.0 + per_bar * len(table)), 3.8),
                           layout="constrained")
    heights = [e["threshold"] if e["threshold"] is not None else 0.0 for e in table]
    bars = ax.bar(range(len(table)), heights, color=[f"C{i % 10}" for i in range(len(table))])
    for bar_, e in zip(bars, table, strict=True):
        text = "< low" if e["threshold"] is None else (
            f">= {e['threshold']:.3g}" if e["status"] == "above_range"
            else f"{e['threshold']:.3g}")
        if e.get("first_failure") is not None and e["threshold"] is not None:
            text += f"\n(fails {e['first_failure']:.3g})"
        ax.text(bar_.get_x() + bar_.get_width() / 2, bar_.get_height(), text, ha="center",
                va="bottom", fontsize=8)
    ax.set_ylim(0.0, 1.2 * max([*heights, 1e-9]))  # room for the labels
    ax.set_xticks(range(len(table)), labels, fontsize=8)
    parameters = sorted({b.parameter for b in spec.bisection})
    ax.set_ylabel(f"largest {' / '.join(parameters)} survived", fontsize=9)
    ax.set_title(f"{spec.name}: thresholds ({', '.join(parameters)})")
    path = out_dir / "thresholds.png"
    plotting.save(fig, path)
    return [*paths, path]


MC_METRICS = ("waist_pitch_span_deg", "waist_roll_span_deg", "est_rms_error_deg",
              "est_max_error_deg")


def _summarise_monte_carlo(spec, rows, out_dir: Path) -> list[Path]:
    from slopebal_drake import plotting

    plt = plotting.plt
    modes = [m for m in spec.estimator_modes if any(r["mode"] == m for r in rows)]
    table = []
    for mode in modes:
        mrows = [r for r in rows if r["mode"] == mode]
        entry = {"mode": mode, "runs": len(mrows),
                 "errors": sum(r["status"] != "ok" for r in mrows),
                 "success_rate": float(np.mean([bool(r.get("success")) for r in mrows]))}
        for metric in MC_METRICS:
            vals = np.array([_metric(r, metric) for r in mrows])
            vals = vals[np.isfinite(vals)]
            for stat, fn in (("mean", np.mean), ("std", np.std), ("p5", lambda x: np.percentile(
                    x, 5)), ("p50", np.median), ("p95", lambda x: np.percentile(x, 95))):
                entry[f"{metric}_{stat}"] = float(fn(vals)) if vals.size else None
        table.append(entry)
    paths = [_write_csv(out_dir / "monte_carlo_summary.csv", table)]
    fig, axs = plt.subplots(1, 1 + len(MC_METRICS), figsize=(3.2 * (1 + len(MC_METRICS)), 3.8),
                            layout="constrained")
    axs[0].bar(range(len(modes)), [e["success_rate"] for e in table],
               color=[f"C{i}" for i in range(len(modes))])
    axs[0].set_xticks(range(len(modes)), modes, fontsize=8, rotation=30, ha="right")
    axs[0].set_ylim(0, 1.05)
    axs[0].set_title("success rate")
    for ax, metric in zip(axs[1:], MC_METRICS, strict=True):
        data = []
        for mode in modes:
            vals = np.array([_metric(r, metric) for r in rows if r["mode"] == mode])
            data.append(vals[np.isfinite(vals)])
        ax.boxplot(data, tick_labels=modes)
        ax.tick_params(labelsize=8)
        ax.tick_params(axis="x", labelrotation=30)
        ax.set_title(metric, fontsize=9)
    fig.suptitle(f"{spec.name}: Monte Carlo ({spec.monte_carlo.samples} samples per mode)")
    path = out_dir / "monte_carlo.png"
    plotting.save(fig, path)
    return [*paths, path]

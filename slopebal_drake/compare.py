"""Compare the numbers of two runs: ``slopebal compare A B``.

The same scenario and seed give the same ``metrics.json`` on one machine, and on another to
the last digits a BLAS kernel changes (``docs/reproducibility.md``); a swapped block changes
some numbers and should leave others alone.  This module says which: it reads two result
files (``metrics.json``, ``margins.json``, any JSON) or two output folders, flattens each into
dotted paths (``variants.logic.recovery_time_s``, ``cop_x_range_m[1]``), and compares the
values path by path.

Numbers agree when ``|a - b| <= atol + rtol * max(|a|, |b|)``; text, flags and ``null`` when
equal.  Paths that measure the machine rather than the robot (:data:`MACHINE_PATHS`: the
real-time factor, wall times, the versions and commit in ``metadata``) are not compared; the
versions and commits are printed above the table instead, so a difference can be traced.

A folder is compared through the result files it holds (the names of :data:`RESULT_FILES`),
and through those of its sub-folders, one level down, matched by name: ``slopebal reproduce``
output against ``slopebal reproduce`` output, one experiment per sub-folder.
"""

from __future__ import annotations

import fnmatch
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

#: The result files a folder is compared through (written by ``slopebal run`` and
#: ``reproduce``, and by ``slopebal margins``).
RESULT_FILES = ("metrics.json", "margins.json")

#: Paths (``fnmatch`` patterns on the dotted path) that depend on the machine and its load,
#: not on the simulation: never compared.
MACHINE_PATHS = ("*realtime_factor*", "*wall_time_s", "metadata", "metadata.*")

#: The metadata shown above the comparison, when a side has it.
PROVENANCE_KEYS = ("git_commit", "git_dirty", "slopebal_drake", "drake", "numpy", "python")


class CompareError(ValueError):
    """A path that cannot be compared (missing, not JSON, nothing in common); one line."""


@dataclass
class Difference:
    """One path present on both sides whose values differ: ``a`` and ``b``."""

    path: str
    a: object
    b: object

    @property
    def relative(self) -> float | None:
        """``|a - b| / max(|a|, |b|)`` for two numbers, else None."""
        if _is_number(self.a) and _is_number(self.b):
            scale = max(abs(self.a), abs(self.b))
            return abs(self.a - self.b) / scale if scale > 0 else 0.0
        return None


@dataclass
class Comparison:
    """What :func:`compare_paths` found.

    Attributes:
        compared: number of values compared (present on both sides, not machine paths).
        differences: the values that differ beyond the tolerance.
        only_a, only_b: paths present on one side only (files and sub-folders included, as
            ``<sub-folder>/<file>``).
        skipped: machine paths left out; ignored: paths left out by ``ignore``.
        provenance: ``{"a": {...}, "b": {...}}`` from each side's ``metadata`` (first file).
        rtol, atol: the tolerance used.
    """

    compared: int = 0
    differences: list[Difference] = field(default_factory=list)
    only_a: list[str] = field(default_factory=list)
    only_b: list[str] = field(default_factory=list)
    skipped: int = 0
    ignored: int = 0
    provenance: dict = field(default_factory=lambda: {"a": {}, "b": {}})
    rtol: float = 1e-6
    atol: float = 1e-12

    @property
    def agree(self) -> bool:
        """No difference and nothing on one side only."""
        return not (self.differences or self.only_a or self.only_b)


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def flatten(data, prefix: str = "") -> dict:
    """``{dotted path: leaf}`` of a JSON value; lists of plain values are indexed too
    (``cop_x_range_m[0]``), empty lists and dicts are leaves."""
    out = {}
    if isinstance(data, dict) and data:
        for key, value in data.items():
            out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    elif isinstance(data, list) and data:
        for i, value in enumerate(data):
            out.update(flatten(value, f"{prefix}[{i}]"))
    else:
        out[prefix] = data
    return out


def values_agree(a, b, rtol: float, atol: float) -> bool:
    """Numbers within ``atol + rtol * max(|a|, |b|)`` (NaN agrees with NaN only); other
    leaves equal."""
    if isinstance(a, bool) or isinstance(b, bool):  # True == 1 in Python; not here
        return type(a) is type(b) and a == b
    if _is_number(a) and _is_number(b):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        if math.isinf(a) or math.isinf(b):
            return a == b
        return abs(a - b) <= atol + rtol * max(abs(a), abs(b))
    return a == b


def _matches(path: str, patterns) -> bool:
    return any(fnmatch.fnmatchcase(path, pattern) for pattern in patterns)


def _load(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise CompareError(f"cannot read {path}: {e.strerror or e}") from None
    except json.JSONDecodeError as e:
        raise CompareError(f"{path} is not JSON ({e.msg} at line {e.lineno})") from None


def result_files(root: Path) -> dict[str, Path]:
    """``{name: file}`` of what ``root`` holds for comparison: itself if it is a file, else
    its :data:`RESULT_FILES` and its sub-folders' (``sub/metrics.json``), one level down."""
    if root.is_file():
        return {root.name: root}
    if not root.is_dir():
        raise CompareError(f"{root} does not exist (give a result file such as metrics.json, "
                           "or a folder written by slopebal run, reproduce, margins or bench)")
    found = {name: root / name for name in RESULT_FILES if (root / name).is_file()}
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        found.update({f"{sub.name}/{name}": sub / name for name in RESULT_FILES
                      if (sub / name).is_file()})
    if not found:
        raise CompareError(f"{root} holds no result file ({', '.join(RESULT_FILES)}, in it or "
                           "in a sub-folder of it)")
    return found


def compare_paths(a: str | Path, b: str | Path, *, rtol: float = 1e-6, atol: float = 1e-12,
                  ignore: tuple[str, ...] = ()) -> Comparison:
    """Compare two result files or output folders (see the module docstring).

    Args:
        a, b: a JSON file each, or a folder each.
        rtol, atol: the tolerance for numbers (relative, absolute); both >= 0.
        ignore: more ``fnmatch`` patterns of dotted paths to leave out (``variants.*.fell``).

    Raises:
        CompareError: a side is missing or unreadable, or the two have no file in common.
    """
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise CompareError(f"{name} must be a finite number >= 0 (got {value!r})")
    a, b = Path(a), Path(b)
    files_a, files_b = result_files(a), result_files(b)
    if a.is_file() and b.is_file():  # two files: compared whatever their names
        files_a, files_b = {"": a}, {"": b}
    elif a.is_file() or b.is_file():  # a file against a folder's file of that name
        name = a.name if a.is_file() else b.name
        folder, files = (b, files_b) if a.is_file() else (a, files_a)
        if name not in files:
            raise CompareError(f"{folder} holds no {name} to compare with")
        files_a, files_b = {"": files_a[name]}, {"": files_b[name]}
    common = [name for name in files_a if name in files_b]
    if not common:
        raise CompareError(f"{a} and {b} have no result file in common ({', '.join(files_a)} "
                           f"against {', '.join(files_b)})")
    out = Comparison(rtol=rtol, atol=atol)
    out.only_a = [name for name in files_a if name not in files_b]
    out.only_b = [name for name in files_b if name not in files_a]
    for name in common:
        data_a, data_b = _load(files_a[name]), _load(files_b[name])
        for side, data in (("a", data_a), ("b", data_b)):
            meta = data.get("metadata") if isinstance(data, dict) else None
            if isinstance(meta, dict) and not out.provenance[side]:
                out.provenance[side] = {k: meta[k] for k in PROVENANCE_KEYS if k in meta}
        flat_a, flat_b = flatten(data_a), flatten(data_b)
        label = f"{name}: " if len(common) > 1 or "/" in name else ""
        for path in flat_a.keys() | flat_b.keys():
            if _matches(path, MACHINE_PATHS):
                out.skipped += 1
                continue
            if _matches(path, ignore):
                out.ignored += 1
                continue
            if path not in flat_b:
                out.only_a.append(f"{label}{path}")
            elif path not in flat_a:
                out.only_b.append(f"{label}{path}")
            else:
                out.compared += 1
                if not values_agree(flat_a[path], flat_b[path], rtol, atol):
                    out.differences.append(Difference(f"{label}{path}", flat_a[path],
                                                      flat_b[path]))
    out.differences.sort(key=lambda d: d.path)
    out.only_a.sort()
    out.only_b.sort()
    return out


def _show(x) -> str:
    if _is_number(x) and isinstance(x, float):
        return f"{x:.10g}"
    return json.dumps(x)


def format_comparison(c: Comparison, a: str, b: str, *, most: int = 50) -> str:
    """The comparison as text: provenance, then a table of the differing values (at most
    ``most`` rows), the paths on one side only, and a last line with the verdict."""
    lines = []
    for side, label in (("a", a), ("b", b)):
        meta = c.provenance[side]
        if meta:
            lines.append(f"{side.upper()} = {label}: "
                         + ", ".join(f"{k} {meta[k]}" for k in PROVENANCE_KEYS if k in meta))
        else:
            lines.append(f"{side.upper()} = {label}")
    if c.differences:
        width = min(100, max(len(d.path) for d in c.differences))
        lines.append("")
        lines.append(f"{'value':{width}s}  {'A':>16s}  {'B':>16s}  {'relative':>9s}")
        for d in c.differences[:most]:
            rel = d.relative
            lines.append(f"{d.path:{width}s}  {_show(d.a):>16s}  {_show(d.b):>16s}  "
                         f"{'' if rel is None else f'{rel:9.2e}'}")
        if len(c.differences) > most:
            lines.append(f"... and {len(c.differences) - most} more")
    for side, paths in (("A", c.only_a), ("B", c.only_b)):
        if paths:
            shown = ", ".join(paths[:10]) + (f", ... ({len(paths)} in all)"
                                             if len(paths) > 10 else "")
            lines.append(f"only in {side}: {shown}")
    tol = f"rtol {c.rtol:g}, atol {c.atol:g}"
    left_out = f"{c.skipped} machine-dependent values" + (
        f" and {c.ignored} matching --ignore" if c.ignored else "") + " not compared"
    if c.agree:
        lines.append(f"all {c.compared} values agree within {tol} ({left_out})")
    else:
        lines.append(f"{len(c.differences)} of {c.compared} values differ beyond {tol}"
                     + (f", {len(c.only_a) + len(c.only_b)} on one side only"
                        if c.only_a or c.only_b else "")
                     + f" ({left_out})")
    return "\n".join(lines)

"""Shared helpers for the blocks' parameter dataclasses: YAML loading and range checks.

The blocks keep their parameters in ``@dataclass(frozen=True)`` types whose two-axis fields are
tuples ``(x, y)``.  ``pydrake.common.yaml.yaml_load_typed`` can neither assign to frozen fields
nor read ``tuple`` types, so :func:`load_params` loads the YAML into a mutable mirror of the
schema (same field names, ``tuple[...]`` read as ``list[float]``) with ``yaml_load_typed`` and
then builds the frozen dataclass from it, which runs its ``__post_init__`` range checks.  Unknown
keys and wrong types are rejected by ``yaml_load_typed``; out-of-range values by the dataclass,
with a ``ValueError`` naming the field.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from pathlib import Path

from pydrake.common.yaml import yaml_load_typed

AXES = ("x", "y")  # two-axis values are [x (lateral), y (sagittal)]

_P = typing.TypeVar("_P")


def _is_dataclass_type(annotation) -> bool:
    return isinstance(annotation, type) and dataclasses.is_dataclass(annotation)


def _mirror_type(annotation):
    """The yaml_load_typed-compatible type for one field annotation."""
    if _is_dataclass_type(annotation):
        return _mutable_mirror(annotation)
    origin = typing.get_origin(annotation)
    if annotation is tuple or origin is tuple:
        args = [a for a in typing.get_args(annotation) if a is not Ellipsis]
        item = args[0] if args else float
        return list[item]
    return annotation


@functools.cache
def _mutable_mirror(schema: type) -> type:
    """A plain (mutable) dataclass with the same fields as ``schema`` (nested ones mirrored)."""
    hints = typing.get_type_hints(schema)
    fields = [
        (f.name, _mirror_type(hints[f.name]), dataclasses.field(default=None))
        for f in dataclasses.fields(schema)
    ]
    return dataclasses.make_dataclass(schema.__name__ + "Yaml", fields)


def _to_mirror(obj):
    """A mirror instance holding the values of the dataclass instance ``obj``."""
    mirror = _mutable_mirror(type(obj))
    values = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            v = _to_mirror(v)
        elif isinstance(v, tuple):
            v = list(v)
        values[f.name] = v
    return mirror(**values)


def _from_mirror(schema: type, loaded):
    """``schema(...)`` from a loaded mirror (runs the schemas' range checks)."""
    hints = typing.get_type_hints(schema)
    values = {}
    for f in dataclasses.fields(schema):
        v = getattr(loaded, f.name)
        if _is_dataclass_type(hints[f.name]):
            v = _from_mirror(hints[f.name], v)
        values[f.name] = v
    return schema(**values)


def load_params(
    schema: type[_P],
    *,
    filename: str | Path | None = None,
    data: str | None = None,
    child_name: str | None = None,
    defaults: _P | None = None,
) -> _P:
    """Load a (frozen) parameter dataclass from YAML with ``yaml_load_typed``.

    Keys missing from the YAML keep the defaults (the paper's values).  Fields that are
    themselves dataclasses are loaded recursively, so a mutable container of frozen parameter
    dataclasses (e.g. a controller's parameters) loads the same way.

    Args:
        schema: the dataclass type, e.g. ``AdmittanceParams``.
        filename: a YAML file (give exactly one of ``filename`` and ``data``).
        data: YAML text.
        child_name: optional top-level key under which the parameters sit.
        defaults: the values of keys the YAML leaves out (default: ``schema()``).

    Returns:
        an instance of ``schema``.

    Raises:
        ValueError: a value is out of range (the message names the field).
        RuntimeError: unknown key or wrong type (from ``yaml_load_typed``).
    """
    if (filename is None) == (data is None):
        raise ValueError("load_params: give exactly one of filename= and data=")
    mirror = _mutable_mirror(schema)
    start = _to_mirror(schema() if defaults is None else defaults)
    kwargs = dict(schema=mirror, child_name=child_name, defaults=start)
    if filename is not None:
        loaded = yaml_load_typed(filename=str(filename), **kwargs)
    else:
        loaded = yaml_load_typed(data=data, **kwargs)
    return _from_mirror(schema, loaded)


# ---- range checks used by the dataclasses' __post_init__ --------------------------------------


def as_pair(owner: str, name: str, value) -> tuple[float, float]:
    """``value`` as a tuple of two finite floats ``(x, y)``; ValueError naming the field."""
    try:
        items = [float(v) for v in value]
    except (TypeError, ValueError):
        raise ValueError(
            f"{owner}.{name} must be a pair [x, y] of numbers (got {value!r})"
        ) from None
    if len(items) != 2:
        raise ValueError(f"{owner}.{name} must have 2 entries [x, y] (got {len(items)})")
    for axis, v in zip(AXES, items, strict=True):
        if not math.isfinite(v):
            raise ValueError(f"{owner}.{name}[{axis}] must be finite (got {v})")
    return items[0], items[1]


def as_vector(owner: str, name: str, value, size: int) -> tuple[float, ...]:
    """``value`` as a tuple of ``size`` finite floats; ValueError naming the field."""
    try:
        items = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be {size} numbers (got {value!r})") from None
    if len(items) != size or not all(math.isfinite(v) for v in items):
        raise ValueError(f"{owner}.{name} must be {size} finite numbers (got {value!r})")
    return items


def as_finite(owner: str, name: str, value) -> float:
    """``value`` as a finite float, else ValueError naming the field (not float()'s own
    TypeError for ``None`` or a string)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be a finite number (got {value!r})") from None
    if not math.isfinite(v):
        raise ValueError(f"{owner}.{name} must be a finite number (got {value!r})")
    return v


def as_count(owner: str, name: str, value) -> int:
    """``value`` as an integer >= 1, else ValueError naming the field (``inf``, ``nan``, a
    fraction, a bool and ``None`` included)."""
    ok = (not isinstance(value, bool) and isinstance(value, int | float)
          and math.isfinite(value) and int(value) == value and value >= 1)
    if not ok:
        raise ValueError(f"{owner}.{name} must be an integer >= 1 (got {value!r})")
    return int(value)


def check_positive(owner: str, name: str, value: float) -> float:
    """``value`` if it is a finite number > 0, else ValueError naming the field."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be finite and > 0 (got {value!r})") from None
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{owner}.{name} must be finite and > 0 (got {value!r})")
    return v


def set_frozen(obj, name: str, value) -> None:
    """Assign a normalised value to a field of a frozen dataclass (inside ``__post_init__``)."""
    object.__setattr__(obj, name, value)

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


def _mirror_type(annotation):
    """The yaml_load_typed-compatible type for one field annotation."""
    origin = typing.get_origin(annotation)
    if annotation is tuple or origin is tuple:
        args = [a for a in typing.get_args(annotation) if a is not Ellipsis]
        item = args[0] if args else float
        return list[item]
    return annotation


@functools.cache
def _mutable_mirror(schema: type) -> type:
    """A plain (mutable) dataclass with the same fields as ``schema``."""
    hints = typing.get_type_hints(schema)
    fields = []
    for f in dataclasses.fields(schema):
        if f.default is not dataclasses.MISSING:
            default = f.default
            value = list(default) if isinstance(default, tuple) else default
            spec = dataclasses.field(default_factory=functools.partial(_copy, value))
        elif f.default_factory is not dataclasses.MISSING:
            spec = dataclasses.field(default_factory=f.default_factory)
        else:
            spec = dataclasses.field()
        fields.append((f.name, _mirror_type(hints[f.name]), spec))
    return dataclasses.make_dataclass(schema.__name__ + "Yaml", fields)


def _copy(value):
    return list(value) if isinstance(value, list) else value


def load_params(
    schema: type[_P],
    *,
    filename: str | Path | None = None,
    data: str | None = None,
    child_name: str | None = None,
) -> _P:
    """Load a frozen parameter dataclass from YAML with ``yaml_load_typed``.

    Keys missing from the YAML keep the dataclass defaults (the paper's values).

    Args:
        schema: the frozen dataclass type, e.g. ``AdmittanceParams``.
        filename: a YAML file (give exactly one of ``filename`` and ``data``).
        data: YAML text.
        child_name: optional top-level key under which the parameters sit.

    Returns:
        an instance of ``schema``.

    Raises:
        ValueError: a value is out of range (the message names the field).
        RuntimeError: unknown key or wrong type (from ``yaml_load_typed``).
    """
    if (filename is None) == (data is None):
        raise ValueError("load_params: give exactly one of filename= and data=")
    mirror = _mutable_mirror(schema)
    kwargs = dict(schema=mirror, child_name=child_name, defaults=mirror())
    if filename is not None:
        loaded = yaml_load_typed(filename=str(filename), **kwargs)
    else:
        loaded = yaml_load_typed(data=data, **kwargs)
    return schema(**{f.name: getattr(loaded, f.name) for f in dataclasses.fields(schema)})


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


def check_positive(owner: str, name: str, value: float) -> float:
    """``value`` if it is a finite number > 0, else ValueError naming the field."""
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{owner}.{name} must be finite and > 0 (got {value!r})")
    return v


def set_frozen(obj, name: str, value) -> None:
    """Assign a normalised value to a field of a frozen dataclass (inside ``__post_init__``)."""
    object.__setattr__(obj, name, value)

"""Shared helpers for the blocks' handling of non-finite inputs (issue 8, reliability).

Every block holds its last valid outputs when one of its inputs is not finite (NaN, inf) and
counts the controller ticks at which that happened; see each block's "Faults" section.  These
helpers work for every scalar type a block supports: a ``float`` is checked directly, an
``AutoDiffXd`` by its value, and a symbolic ``Expression`` only when it is a constant (an
expression of variables is taken as finite, so ``ToSymbolic`` and ``Linearize`` see the
fault-free equations).  The fault counters are monitoring values, not dynamics: they are built
as constants (no derivatives), so a linearisation of a block sees them as decoupled and static.
"""

from __future__ import annotations

import math

import numpy as np


def scalar_value(x) -> float | None:
    """The float value of a scalar of any supported type; None for a non-constant Expression."""
    if isinstance(x, (float, int, np.floating, np.integer)):
        return float(x)
    value = getattr(x, "value", None)
    if callable(value):  # AutoDiffXd
        return float(value())
    get_variables = getattr(x, "GetVariables", None)
    if callable(get_variables):  # symbolic Expression
        if len(get_variables()) == 0:
            try:
                return float(x.Evaluate())
            except RuntimeError:  # "NaN is detected during Symbolic computation"
                return math.nan
        return None
    return float(x)


def all_finite(*arrays) -> bool:
    """True if every element of every array is finite (symbolic variables count as finite)."""
    for a in arrays:
        arr = np.asarray(a)
        if arr.dtype != object:
            if not np.isfinite(arr).all():
                return False
            continue
        for x in arr.reshape(-1):
            v = scalar_value(x)
            if v is not None and not math.isfinite(v):
                return False
    return True


def constants(T, values) -> np.ndarray:
    """``values`` as a vector of scalar type ``T`` without derivatives."""
    if T is float:
        return np.asarray(values, dtype=float)
    return np.array([T(float(v)) for v in values], dtype=object)


def floats_finite(*arrays) -> bool:
    """:func:`all_finite` for float arrays (or sequences), without numpy reductions.

    A sum of floats is finite when every term is (a non-finite sum, from a non-finite term or
    from an overflow, falls back to checking every element), so the common case costs one
    ``tolist`` and one ``sum`` per array instead of an ``isfinite`` array and its reduction.
    """
    values = [a.tolist() if isinstance(a, np.ndarray) else list(a) for a in arrays]
    if math.isfinite(sum(sum(v) for v in values)):
        return True
    return all(math.isfinite(x) for v in values for x in v)


class _FrozenTuple(tuple):
    """A tuple of floats that ``copy.deepcopy`` shares instead of rebuilding.

    Drake clones a Python abstract state value with ``copy.deepcopy`` whenever it copies the
    state (twice per tick for an unrestricted update); a tuple of floats is immutable, so
    sharing it is safe and free.
    """

    __slots__ = ()

    def __deepcopy__(self, memo):
        return self


def frozen_tuple(values) -> tuple:
    """``values`` as a tuple of floats that deepcopy shares: the float paths' fault memories.

    Not a numpy array on purpose: in the 1 kHz loop each numpy call on a small array
    (``np.array``, ``np.concatenate``) costs 10-18 us, its code having been evicted from the CPU
    caches by the plant's step; building a tuple costs about 1 us.
    """
    return _FrozenTuple(values)

"""Test-suite set-up: headless plotting and single-threaded numerics on the shared machine."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


import numpy as np  # noqa: E402
import pytest  # noqa: E402


def _destabilising_gain(L, *, k_max: float = 1e4, rtol: float = 1e-7) -> float:
    """The loop-gain factor nearest 1 (in log) at which the closed loop ``feedback(k L, 1)``
    stops being stable, from its eigenvalues alone (state matrix ``A - k B (I + k D)^-1 C``,
    SISO): a scan of ``k`` up to ``k_max`` and down to ``1 / k_max``, then bisection; ``inf``
    if none.  The definition of the gain margin, independent of any crossing search."""
    A, B, C, D = (np.asarray(M, float) for M in (L.A, L.B, L.C, L.D))

    def unstable(k):
        acl = A - k * B @ np.linalg.solve(np.eye(1) + k * D, C)
        return np.abs(np.linalg.eigvals(acl)).max() >= 1.0

    assert not unstable(1.0), "the loop must be stable at k = 1"
    found = []
    for ks in (np.geomspace(1.0, k_max, 600), np.geomspace(1.0, 1.0 / k_max, 600)):
        for inside, outside in zip(ks[:-1], ks[1:], strict=True):
            if unstable(outside):
                while abs(outside / inside - 1.0) > rtol:
                    mid = np.sqrt(inside * outside)
                    inside, outside = (inside, mid) if unstable(mid) else (mid, outside)
                found.append(float(np.sqrt(inside * outside)))
                break
    return min(found, key=lambda k: abs(np.log(k))) if found else float("inf")


@pytest.fixture
def destabilising_gain():
    """:func:`_destabilising_gain`: the gain margin by its definition, for the margin tests."""
    return _destabilising_gain


# The suite runs on every core (pytest-xdist; pyproject.toml's addopts): each test file goes
# whole to one worker (`--dist loadfile`), so its module-scoped simulations run once, and a
# worker takes the next file in collection order as it nears the end of its current one
# (`--no-loadscope-reorder`; xdist's default orders files by their number of tests, which put
# test_cli_errors' 6 s of many cases first and left one worker 200 s idle at the end, 696 s of
# test time against 497 s). These four files took at least 591 s of the 754 s on one process
# on 2026-12-21 (notebooks 192 s, experiments 173 s, linearisation 153 s, sweep 73 s): handed
# out first, they are shared between the workers while the many short files even out the end
# (measured: 647 s and 672 s of test time per worker). test_full_robot_slope.py (2026-12-24,
# 100 s on one process on a host that ran the suite in 3.7 min) joins them. On one process
# the order changes nothing but the output's.
_HEAVY_FIRST = ("test_notebooks.py", "test_experiments.py", "test_sweep.py",
                "test_full_robot_linearization.py", "test_full_robot_slope.py")


def pytest_collection_modifyitems(config, items):
    def rank(item):
        name = item.path.name
        return _HEAVY_FIRST.index(name) if name in _HEAVY_FIRST else len(_HEAVY_FIRST)

    items.sort(key=rank)  # stable: every file keeps its own order

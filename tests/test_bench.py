"""The benchmark's code paths on a tiny duration: keys, JSON, CLI (nothing here is timed)."""

import json

import numpy as np
import pytest

from slopebal_drake import bench
from slopebal_drake.cli import main

TOP_KEYS = ("plant_only_rtf", "closed_loop_rtf", "cost_ratio", "controller_tick_median_us",
            "controller_tick_p99_us", "blocks", "ik", "other_systems", "fell", "repeats")
IK_KEYS = ("solve_median_us", "solve_p99_us", "solve_max_us", "iterations_median",
           "iterations_max", "failures", "fallbacks", "max_com_error_m")


def _check_contact(entry, sim_seconds, repeats):
    for key in TOP_KEYS:
        assert key in entry, key
    for key in ("plant_only_rtf", "closed_loop_rtf", "cost_ratio", "controller_tick_median_us",
                "controller_tick_p99_us"):
        assert np.isfinite(entry[key]) and entry[key] > 0, key
    assert set(entry["blocks"]) == set(bench.BLOCKS)
    for name, stats in entry["blocks"].items():
        assert stats["median_us"] > 0 and stats["p99_us"] >= stats["median_us"], name
        assert stats["callbacks_per_tick"] >= 1.0, name  # every block runs each tick
    # The per-block counts add up to the controller's; the floor is finite (its sign is not
    # asserted: over 10 ms of simulation the no-op blocks' cost is within the timing noise).
    assert entry["controller_callbacks_per_tick"] == pytest.approx(
        sum(b["callbacks_per_tick"] for b in entry["blocks"].values()))
    assert np.isfinite(entry["python_callback_floor_us"])
    assert entry["controller_tick_floor_us"] == pytest.approx(
        entry["controller_callbacks_per_tick"] * entry["python_callback_floor_us"])
    for name in ("ft", "imu", "encoders", "ground_truth"):
        assert name in entry["other_systems"]
    for key in IK_KEYS:
        assert key in entry["ik"], key
    assert entry["ik"]["n_solves"] == round(sim_seconds / 1e-3)
    assert entry["ik"]["failures"] == 0
    assert entry["ik"]["max_com_error_m"] < 0.5e-3
    assert len(entry["repeats"]) == repeats
    assert not entry["fell"] and not entry["errors"]


@pytest.fixture(scope="module")
def small_bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    return out, bench.run_bench(out, sim_seconds=0.01, repeats=2, contacts=bench.CONTACTS,
                                verbose=False)


def test_run_bench_writes_the_keys_for_both_contacts(small_bench):
    out, result = small_bench
    on_disk = json.loads((out / "bench.json").read_text())
    assert on_disk["point"]["blocks"].keys() == result["point"]["blocks"].keys()
    for contact in bench.CONTACTS:
        _check_contact(on_disk[contact], 0.01, 2)
    assert on_disk["settings"]["controller_period_s"] == 1e-3
    assert on_disk["metadata"]["drake"] and on_disk["metadata"]["machine"]["cpu_count"]
    assert on_disk["timer_overhead_us"] > 0
    table = bench.format_table(on_disk)
    assert "closed-loop RTF" in table and "hydroelastic" in table


def test_instrumentation_is_exclusive_and_restores_leaf_system():
    from pydrake.systems.framework import LeafSystem

    # A fake clock that only the callbacks advance: the inner one "takes" 1000 units, the
    # outer 1 of its own around the inner's, so exclusive accounting gives exactly 1000 and 1
    # per call (wall time would make this depend on the machine's load).
    now = [0.0]
    original = LeafSystem.DeclareVectorOutputPort
    inst = bench._Instrument(clock=lambda: now[0])
    with inst.patch():
        class Inner(LeafSystem):
            def __init__(self):
                super().__init__()
                self.DeclareVectorOutputPort("y", 1, self._calc)

            def _calc(self, context, output):
                now[0] += 1000.0
                output.SetFromVector([context.get_time()])

        class Outer(LeafSystem):
            def __init__(self, inner):
                super().__init__()
                self.inner, self.ctx = inner, inner.CreateDefaultContext()
                self.DeclareVectorOutputPort("z", 1, self._calc)

            def _calc(self, context, output):
                now[0] += 1.0
                self.ctx.SetTime(context.get_time())  # invalidates the inner cache
                output.SetFromVector(self.inner.get_output_port().Eval(self.ctx))

        inner = Inner()
        outer = Outer(inner)
    assert LeafSystem.DeclareVectorOutputPort is original
    ctx = outer.CreateDefaultContext()
    for k in range(5):
        ctx.SetTime(k * 1e-3)
        outer.get_output_port().Eval(ctx)
    inner_t = inst._total[id(inner)][0]
    outer_t = inst._total[id(outer)][0]
    assert inst.calls[id(inner)] == 5 and inst.calls[id(outer)] == 5
    assert inner_t == 5000.0  # five inner calls of 1000
    assert outer_t == 5.0  # the outer's own 1 per call: the inner's 1000 excluded


def test_cli_bench_point_only(tmp_path, capsys):
    status = main(["bench", "--out", str(tmp_path), "--seconds", "0.005", "--repeats", "1",
                   "--contact", "point", "--quiet"])
    assert status == 0
    data = json.loads((tmp_path / "bench.json").read_text())
    assert "point" in data and "hydroelastic" not in data
    _check_contact(data["point"], 0.005, 1)
    assert "plant-only RTF" in capsys.readouterr().out


def test_cli_bench_bad_repeats(tmp_path, capsys):
    assert main(["bench", "--out", str(tmp_path), "--repeats", "0"]) == 2
    assert "--repeats" in capsys.readouterr().err


def test_callback_floor_diagram_runs_two_callbacks_per_block_per_tick():
    """n no-op blocks in a chain: n updates and n - 1 output evaluations per 1 ms tick."""
    from pydrake.systems.analysis import Simulator

    s = bench._scenario(bench.DEFAULT_SCENARIO, "point")
    inst = bench._Instrument()
    with inst.patch():
        diagram, _ = bench.build_callback_floor(s, n_blocks=3)
    simulator = Simulator(diagram)
    simulator.Initialize()
    inst.reset()
    inst.attach(simulator)
    simulator.AdvanceTo(0.005)
    calls = {name: n for name, n in inst.calls_per_tick().items() if name.startswith("noop_")}
    assert sorted(calls) == ["noop_0", "noop_1", "noop_2"]
    assert sum(calls.values()) == pytest.approx(2 * 3 - 1)

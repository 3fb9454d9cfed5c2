"""Parameter studies (slopebal_drake.sweep): spec loading, expansion, the Dask runner's fault
tolerance and resumption (with injected run functions), and the shipped _ci specs end to end
with two workers."""

import csv
import dataclasses
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from slopebal_drake import sweep
from slopebal_drake.cli import main as cli_main
from slopebal_drake.scenario import ScenarioError, load_scenario

TESTS_DIR = Path(__file__).resolve().parent
DOCS_STUDIES = TESTS_DIR.parent / "docs" / "studies"
MARKERS_ENV = "SLOPEBAL_TEST_SWEEP_MARKERS"

FAULTY_SPEC = """
name: faulty
base: flat_balance
estimator_modes: [logic]
grid:
  - name: g
    axes:
      - name: rate
        values: [1, 2, 3, 4, 5, 6]
        paths: [board.pitch.ramp_rate_deg_s]
"""


# ---- run functions injected into the workers (imported there by name: tests/ on PYTHONPATH)
def fake_run(run):
    """A stand-in for a simulation: value 2 raises, value 3 kills its worker process."""
    rate = dict(run.params)["rate"]
    marker_dir = Path(os.environ[MARKERS_ENV])
    (marker_dir / f"{run.run_id}.{os.getpid()}.{time.time_ns()}").write_text("")
    if rate == 2:
        raise RuntimeError("injected failure")
    if rate == 3:
        time.sleep(0.3)  # mid-run
        os._exit(13)
    time.sleep(0.2)
    return {"metrics": {"success": rate < 5, "waist_pitch_span_deg": rate,
                        "est_rms_error_deg": 0.1 * rate}, "log": {"t": [0.0, 0.05]}}


def _executions(marker_dir: Path) -> list[str]:
    return sorted(p.name.split(".")[0] for p in marker_dir.iterdir())


@pytest.fixture
def worker_env(tmp_path, monkeypatch):
    """Spawned workers import this module (PYTHONPATH) and write markers to a folder."""
    markers = tmp_path / "markers"
    markers.mkdir()
    monkeypatch.setenv(MARKERS_ENV, str(markers))
    path = os.environ.get("PYTHONPATH", "")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(TESTS_DIR), path) if p))
    return markers


# ---- spec loading -------------------------------------------------------------------------
_MC = "monte_carlo: {parameters: [{path: seed}]}"  # the smallest valid study body


def _grid(name: str, axis: str, values: str) -> str:
    return (f"{{name: '{name}', axes: [{{name: '{axis}', values: {values}, "
            "paths: [board.pitch.offset_deg]}]}")


@pytest.mark.parametrize("text, field", [
    ("nme: x\ngrid: []", "unknown field nme"),
    ("name: x\nestimator_modes: [magic]\nmonte_carlo: {parameters: [{path: seed}]}",
     "estimator_modes[0]"),
    ("name: x\nduration_s: -1\nmonte_carlo: {parameters: [{path: seed}]}", "duration_s"),
    ("name: x", "at least one of grid"),
    ("name: x\ngrid: [{name: g, axes: []}]", "grid[0].axes"),
    ("name: x\ngrid: [{name: g, axes: [{name: a, values: [1], paths: [board.nope]}]}]",
     "unknown field 'nope'"),
    ("name: x\ngrid: [{name: g, axes: [{name: a, values: [99], paths: [board.pitch.offset_deg]"
     "}]}]", "g (logic, a=99): board.pitch: peak angle"),
    ("name: x\ngrid: [{name: g, axes: [{name: a, values: [1, 2], paths: [duration_s], "
     "scales: [1, 2]}]}]", "grid[0].axes[0].scales"),
    ("name: x\nbisection: [{name: b, parameter: impact_speed_m_s, low: 2, high: 1}]",
     "bisection[0]: low must be < high"),
    ("name: x\nmonte_carlo: {samples: 0, parameters: [{path: seed}]}", "monte_carlo.samples"),
    ("name: x\nmonte_carlo: {parameters: [{path: seed, kind: beta}]}",
     "monte_carlo.parameters[0].kind"),
    ("name: x\nmonte_carlo: {parameters: [{path: seed, kind: uniform, low: 0.5, high: 0.5}]}",
     "integer field"),
    ("name: x\nset: {duration_s: abc}\nmonte_carlo: {parameters: [{path: seed}]}",
     "setting 'duration_s': a number field (got the string 'abc')"),
    ("name: x\nset: {duration_s: [1]}\nmonte_carlo: {parameters: [{path: seed}]}",
     "set.duration_s must be a number or a string"),
    ("name: [1\n", "not valid YAML"),
    ("name: x\nset: {controller.period_s: 1e-3}\nmonte_carlo: {parameters: [{path: seed}]}",
     "setting 'controller.period_s': a number field (got the string '1e-3'; YAML reads 1e-3 "
     "as text: write 1.0e-3)"),
    ("name: x\ngrid: [{name: g, axes: [{name: a, values: [1], paths: [board.pitch.offset_deg]}, "
     "{name: a, values: [2], paths: [board.roll.offset_deg]}]}]",
     "grid[0].axes[1].name 'a' is used twice in grid[0].axes"),
    ("name: x\ngrid: [{name: g, axes: [{name: mode, values: [1], paths: [board.pitch.offset_deg]"
     "}]}]", "grid[0].axes[0].name must not be one of run_id, group, mode, status, error, wall_s"),
    ("name: x\nmonte_carlo: {parameters: [{path: sensors.ft_force_std_n, high: 1}, "
     "{path: sensors.ft_force_std_n, low: 1, high: 2}]}",
     "monte_carlo.parameters[1].path 'sensors.ft_force_std_n' is given twice"),
    ("name: x\nbisection: [{name: b, parameter: seed, low: 0, high: 10}]",
     "bisection[0].parameter must name a number (float) field or a derived parameter "
     "(impact_speed_m_s, K_s_error_x, K_s_error_y): 'seed' is an integer field"),
    ("name: x\nbisection: [{name: b, parameter: impact.enabled, low: 0, high: 1}]",
     "'impact.enabled' is a true/false field"),
    ("[1, 2]", "a study must be a YAML mapping"),
    (f"name: 'a b'\n{_MC}", "name must be letters, digits, '_', '-', '.' (got 'a b')"),
    (f"name: x\nestimator_modes: []\n{_MC}", "estimator_modes must list at least one mode"),
    (f"name: x\nestimator_modes: [logic, logic]\n{_MC}", "estimator_modes lists a mode twice"),
    (f"name: x\ngrid: [{_grid('g h', 'a', '[1]')}]", "grid[0].name must be letters"),
    (f"name: x\ngrid: [{_grid('g', 'a', '[1]')}, {_grid('g', 'a', '[1]')}]",
     "grid[1].name 'g' is used twice"),
    (f"name: x\ngrid: [{_grid('g', 'a-b', '[1]')}]", "grid[0].axes[0].name must be letters"),
    (f"name: x\ngrid: [{_grid('g', 'a', '[]')}]", "grid[0].axes[0].values must list at least"),
    (f"name: x\ngrid: [{_grid('g', 'a', '[1, 1]')}]", "grid[0].axes[0].values lists a value twice"),
    ("name: x\ngrid: [{name: g, axes: [{name: a, values: [1], paths: []}]}]",
     "grid[0].axes[0].paths must list at least one scenario path"),
    ("name: x\nbisection: [{name: b, parameter: impact_speed_m_s, low: 0.5, high: 1, "
     "tolerance: 0}]", "bisection[0].tolerance must be > 0"),
    ("name: x\nbisection: [{name: b, parameter: impact_speed_m_s, low: 0.5, high: 1, "
     "max_iterations: 31}]", "bisection[0].max_iterations must be in [0, 30] (got 31)"),
    ("name: x\nmonte_carlo: {seed: -1, parameters: [{path: seed}]}",
     "monte_carlo.seed must be >= 0"),
    ("name: x\nmonte_carlo: {parameters: []}", "monte_carlo.parameters must list at least one"),
    ("name: x\nmonte_carlo: {parameters: [{path: board.friction, low: 0.9, high: 0.5}]}",
     "monte_carlo.parameters[0]: low must be <= high"),
    ("name: x\nmonte_carlo: {parameters: [{path: board.friction, kind: normal, std: -1}]}",
     "monte_carlo.parameters[0].std must be >= 0"),
    ("name: x\nmonte_carlo: {parameters: [{path: controller.estimator_mode, kind: choice, "
     "values: []}]}", "monte_carlo.parameters[0].values must list at least one value"),
    ("name: x\nmonte_carlo: {parameters: [{path: board.friction, low: .inf, high: 1}]}",
     "monte_carlo.parameters[0].low must be finite"),
    (f"name: x\nset: {{'board..friction': 1.0}}\n{_MC}",
     "setting 'board..friction': not a scenario path"),
    (f"name: x\nset: {{'board.friction[0]': 1.0}}\n{_MC}",
     "setting 'board.friction[0]': index [0] of a non-list"),
    (f"name: x\nset: {{K_s_error_x: 20.0}}\n{_MC}", "K_s_error_x must be in (-0.9, 10)"),
])
def test_bad_specs_are_one_line_errors_naming_the_field(text, field):
    with pytest.raises(sweep.StudyError) as info:
        sweep.study_from_yaml_text(text)
    message = str(info.value)
    assert field in message
    assert "\n" not in message


def test_load_study_names_the_file_and_unknown_names():
    with pytest.raises(sweep.StudyError, match="unknown study 'nope'"):
        sweep.load_study("nope")
    assert {"envelope", "envelope_ci", "impact_threshold", "impact_threshold_ci",
            "robustness", "robustness_ci", "speedup"} <= set(sweep.builtin_studies())


def test_shipped_specs_expand():
    full = sweep.load_study("envelope")
    runs = sweep.expand_study(full)
    assert len(runs) == (2 * 36 + 7) * 5
    assert set(full.estimator_modes) == {"logic", "always_update", "none", "imu_pi",
                                         "cop_integral"}
    assert len({r.run_id for r in runs}) == len(runs)
    # Experiment II's board motion (14 deg p2p, from 0 to -14 deg) is one value of each axis.
    r = next(r for r in runs if r.group == "pitch_sine" and dict(r.params) == {
        "p2p_deg": 12.0, "period_s": 3.0})
    s = sweep.scenario_for_run(r)
    assert s.board.pitch.offset_deg == -6.0 and s.board.pitch.sinusoids[0].amplitude_deg == 6.0
    roll = next(r for r in runs if r.group == "roll_sine")
    s = sweep.scenario_for_run(roll)
    assert len(s.board.roll.sinusoids) == 1 and s.board.pitch.sinusoids[0].amplitude_deg == 0
    assert len(sweep.expand_study(sweep.load_study("robustness"))) == 50 * 5


def test_impact_scan_runs_every_speed_of_its_grids_in_each_contact_setting():
    runs = sweep.expand_study(sweep.load_study("impact_scan"))
    assert len(runs) == (26 + 21 + 21) * 2
    by_group = {}
    for r in runs:
        s = sweep.scenario_for_run(r)
        speed = dict(r.params)["impact_speed_m_s"]
        # the release angle gives that speed at the 5 deg impact: v^2 = 2 g L (cos 5 - cos a)
        im = s.impact
        v = math.sqrt(2 * 9.81 * im.length_m * (math.cos(math.radians(im.impact_angle_deg))
                                                - math.cos(math.radians(im.release_angle_deg))))
        assert v == pytest.approx(speed, rel=1e-9)
        by_group.setdefault(r.group, set()).add((s.contact, im.catch, speed))
    assert {c for g in by_group.values() for c, _, _ in g} == {"point", "hydroelastic"}
    assert all(catch for _, catch, _ in by_group["pads_caught"])
    assert not any(catch for _, catch, _ in by_group["pads"] | by_group["point"])
    assert all(c == "point" for c, _, _ in by_group["point"])
    assert sweep.load_study("impact_threshold").bisection[0].parameter == "impact_speed_m_s"


def _bob_speed(s) -> float:
    """The bob's speed at the strike, from energy (no friction; Drake's g = 9.81 m/s^2):
    ``v = sqrt(2 g L (cos(impact angle) - cos(release angle)))`` [m/s]."""
    im = s.impact
    return math.sqrt(2 * 9.81 * im.length_m * (math.cos(math.radians(im.impact_angle_deg))
                                               - math.cos(math.radians(im.release_angle_deg))))


def test_impact_gains_sets_only_the_sagittal_pair():
    """Each bisection of impact_gains runs Experiment I with its name's K_d^y, B_d^y, the
    experiments' lateral pair and stiff formula, the impact speed it bisects on, and the rigid
    robot variant where its name says so."""
    import re

    spec = sweep.load_study("impact_gains")
    base = load_scenario("experiment_I")
    assert len(spec.bisection) == 5
    for b in spec.bisection:
        rigid, K, B = re.fullmatch(r"(rigid_)?Kd(\d+)_Bd(\d+)", b.name).groups()
        K, B = float(K), float(B)
        s = sweep.scenario_for_run(sweep.bisection_run(spec, b, "logic", 1.15))
        assert s.robot_variant == ("rigid" if rigid else base.robot_variant)
        assert s.controller.K_d == [base.controller.K_d[0], K]
        assert s.controller.B_d == [base.controller.B_d[0], B]
        assert s.controller.compliant == base.controller.compliant
        assert _bob_speed(s) == pytest.approx(1.15, rel=1e-9)


def test_impact_springs_scales_only_the_groups_its_names_say():
    """Each bisection of impact_springs runs Experiment I with the springs of the groups in its
    name (``all``: every group; ``legs_waist``: those two) multiplied by its ``_x<scale>``, the
    others at the data sheet's, on the hydroelastic pads if it starts with ``pads_``, and
    nothing else changed but the impact speed."""
    import dataclasses
    import re

    spec = sweep.load_study("impact_springs")
    base = load_scenario("experiment_I")
    assert spec.estimator_modes == ["logic", "always_update"]
    for b in spec.bisection:
        pads, groups, scale = re.fullmatch(r"(pads_)?(\w+?)_x(\d+)", b.name).groups()
        named = {"all": {"legs", "waist", "arms"}, "legs_waist": {"legs", "waist"}}.get(
            groups, {groups})
        s = sweep.scenario_for_run(sweep.bisection_run(spec, b, "logic", 1.15))
        for group in ("legs", "waist", "arms"):
            expected = float(scale) if group in named else 1.0
            assert getattr(s.spring_scale, group) == expected, (b.name, group)
        assert s.robot_variant == "series_elastic"
        assert s.contact == ("hydroelastic" if pads else base.contact)
        assert s.controller == dataclasses.replace(base.controller, estimator_mode="logic")
        assert _bob_speed(s) == pytest.approx(1.15, rel=1e-9)


def _changed_fields(s, base):
    """The top-level scenario fields of ``s`` that differ from ``base`` (bookkeeping aside)."""
    import dataclasses

    ignore = {"name", "description", "compare_estimator_modes"}
    return {f.name for f in dataclasses.fields(base)
            if f.name not in ignore and getattr(s, f.name) != getattr(base, f.name)}


def test_impact_threshold_hydroelastic_is_experiment_I_on_the_pads():
    """The hydroelastic threshold study's runs are Experiment I with only the contact model
    changed (and the impact speed it bisects on)."""
    import dataclasses

    spec = sweep.load_study("impact_threshold_hydroelastic")
    (b,) = spec.bisection
    assert b.parameter == "impact_speed_m_s" and spec.estimator_modes == ["logic", "always_update"]
    s = sweep.scenario_for_run(sweep.bisection_run(spec, b, "logic", 1.15))
    base = load_scenario("experiment_I")
    assert s.contact == "hydroelastic" and base.contact == "point"
    assert _changed_fields(s, base) <= {"contact", "impact", "controller"}
    assert s.controller == dataclasses.replace(base.controller, estimator_mode="logic")
    release = dataclasses.replace(s.impact, release_angle_deg=base.impact.release_angle_deg)
    assert release == base.impact
    assert _bob_speed(s) == pytest.approx(1.15, rel=1e-9)


def test_impact_strike_moves_only_the_strike():
    """Each bisection of impact_strike runs Experiment I with the bob on the side and at the
    height its name says (``front_h067``: front face, 0.67 m), nothing else changed but the
    impact speed (and the estimator mode)."""
    import dataclasses
    import re

    spec = sweep.load_study("impact_strike")
    base = load_scenario("experiment_I")
    assert spec.estimator_modes == ["logic", "always_update"]
    assert {b.name for b in spec.bisection} == {"front_h067", "front_h090", "back_h080",
                                               "back_h067"}
    for b in spec.bisection:
        side, h = re.fullmatch(r"(front|back)_h(\d{3})", b.name).groups()
        s = sweep.scenario_for_run(sweep.bisection_run(spec, b, "logic", 1.15))
        assert s.impact.direction == side and s.impact.target_height_m == int(h) / 100
        assert _changed_fields(s, base) <= {"impact", "controller"}, b.name
        assert s.controller == dataclasses.replace(base.controller, estimator_mode="logic")
        moved = dataclasses.replace(base.impact, direction=side, target_height_m=int(h) / 100,
                                    release_angle_deg=s.impact.release_angle_deg)
        assert s.impact == moved
        assert _bob_speed(s) == pytest.approx(1.15, rel=1e-9)


def test_impact_time_step_changes_only_the_plant_step():
    """Each bisection of impact_time_step runs Experiment I with the plant's step its name
    says (``dt_0_25ms``: 0.25 ms), the controller's period left at T = 1 ms, on the pads if
    it starts with ``pads_``."""
    import dataclasses
    import re

    spec = sweep.load_study("impact_time_step")
    base = load_scenario("experiment_I")
    for b in spec.bisection:
        pads, ms = re.fullmatch(r"(pads_)?dt_(\d+_\d+)ms", b.name).groups()
        s = sweep.scenario_for_run(sweep.bisection_run(spec, b, "logic", 1.15))
        assert s.time_step_s == pytest.approx(float(ms.replace("_", ".")) * 1e-3, rel=1e-12)
        assert s.time_step_s < base.time_step_s
        assert s.controller == dataclasses.replace(base.controller, estimator_mode="logic")
        assert s.controller.period_s == 1e-3
        assert s.contact == ("hydroelastic" if pads else base.contact)
        assert _changed_fields(s, base) <= {"impact", "controller", "time_step_s", "contact"}
        assert _bob_speed(s) == pytest.approx(1.15, rel=1e-9)


def test_slope_gains_sets_only_the_sagittal_pair():
    """Each run of slope_gains is Experiment II with its K_d^y and B_d^y, the experiments'
    lateral pair, eq. (13) and nothing else changed."""
    import dataclasses

    spec = sweep.load_study("slope_gains")
    base = load_scenario("experiment_II")
    runs = sweep.expand_study(spec)
    assert len(runs) == 18
    for r in runs:
        p = dict(r.params)
        s = sweep.scenario_for_run(r)
        assert s.controller == dataclasses.replace(
            base.controller, K_d=[base.controller.K_d[0], p["K_d_y"]],
            B_d=[base.controller.B_d[0], p["B_d_y"]], estimator_mode="logic")
        assert _changed_fields(s, base) <= {"controller"}
    assert {(110.0, 50.0), (400.0, 120.0)} <= {(dict(r.params)["K_d_y"], dict(r.params)["B_d_y"])
                                               for r in runs}  # the paper's and the experiments'


def test_set_scenario_value_paths_and_derived_parameters():
    s = load_scenario("experiment_I")
    sweep.set_scenario_value(s, "board.roll.sinusoids[0].period_s", 3.0)  # appended
    assert s.board.roll.sinusoids[0].period_s == 3.0
    sweep.set_scenario_value(s, "bottle.enabled", 1)
    assert s.bottle.enabled is True
    with pytest.raises(ScenarioError, match="0 or 1"):
        sweep.set_scenario_value(s, "bottle.enabled", 0.5)
    with pytest.raises(ScenarioError, match="out of range"):
        sweep.set_scenario_value(s, "board.roll.sinusoids[3].period_s", 3.0)
    sweep.set_scenario_value(s, "impact_speed_m_s", 0.81)
    assert _bob_speed(s) == pytest.approx(0.81, rel=1e-12)
    assert sweep.impact_speed(s) == pytest.approx(0.81, rel=1e-12)  # the study tables' column
    assert _bob_speed(load_scenario("experiment_I")) == pytest.approx(1.15, abs=0.01)
    sweep.set_scenario_value(s, "K_s_error_y", -0.3)
    from slopebal_drake.systems.discrete_admittance import K_S_IDENTIFIED

    assert s.controller.K_s == pytest.approx([K_S_IDENTIFIED["series_elastic"][0],
                                              0.7 * K_S_IDENTIFIED["series_elastic"][1]])


def test_apply_settings_refuses_settings_of_a_disabled_body():
    """Settings of the pendulum or the bottle are refused where that body is disabled (the run
    would ignore them); enabling it in the same settings, in any order, makes them count."""
    s = load_scenario("experiment_II")  # no pendulum, no bottle
    assert not s.impact.enabled and not s.bottle.enabled
    for path, value in [("impact_speed_m_s", 0.5), ("impact.mass_kg", 3.0),
                        ("bottle.mass_kg", 0.3)]:
        with pytest.raises(ScenarioError, match=rf"'{re.escape(path)}': this scenario has no"):
            sweep.apply_settings(load_scenario("experiment_II"), [(path, value)])
    sweep.apply_settings(s, [("impact_speed_m_s", 0.5), ("impact.length_m", 1.0),
                             ("impact.enabled", 1), ("bottle.mass_kg", 0.3),
                             ("bottle.enabled", 1)])
    assert s.impact.enabled and s.impact.length_m == 1.0 and s.bottle.mass_kg == 0.3
    assert _bob_speed(s) == pytest.approx(0.5, rel=1e-12)  # for the final 1 m rod
    with pytest.raises(ScenarioError, match="'impact.mass_kg': this scenario has no impact"):
        sweep.apply_settings(load_scenario("experiment_I"),
                             [("impact.mass_kg", 3.0), ("impact.enabled", 0)])


def test_apply_settings_refuses_settings_of_a_disabled_controller_option():
    """The same for a section deeper down: controller.sag_compensation has an enabled flag,
    off by default, and its time constant would be ignored while it is off."""
    path = "controller.sag_compensation.time_constant_s"
    with pytest.raises(ScenarioError, match=re.escape(
            f"'{path}': this scenario has no controller.sag_compensation "
            "(controller.sag_compensation.enabled is false)")):
        sweep.apply_settings(load_scenario("experiment_I"), [(path, 0.5)])
    s = load_scenario("experiment_I")
    sweep.apply_settings(s, [(path, 0.5), ("controller.sag_compensation.enabled", 1)])
    assert s.controller.sag_compensation.enabled
    assert s.controller.sag_compensation.time_constant_s == 0.5


def test_estimator_mode_settings_the_run_would_ignore_are_refused():
    """Experiment I runs each mode of compare_estimator_modes, so a --set of
    controller.estimator_mode would not reach the run; a study runs its estimator_modes, so
    neither setting would."""
    with pytest.raises(ScenarioError, match="compare_estimator_modes \\(logic, always_update\\)"):
        sweep.apply_settings(load_scenario("experiment_I"), [("controller.estimator_mode", "none")])
    s = load_scenario("experiment_II")  # one mode: the setting is the run's
    sweep.apply_settings(s, [("controller.estimator_mode", "none")])
    assert s.controller.estimator_mode == "none"
    s = load_scenario("experiment_I")
    sweep.apply_settings(s, [("compare_estimator_modes[0]", "none")])
    assert s.compare_estimator_modes == ["none", "always_update"]
    for path in ("controller.estimator_mode", "compare_estimator_modes[0]"):
        text = f"""
name: modes
base: experiment_II
set: {{"{path}": none}}
estimator_modes: [logic]
grid:
  - {{name: g, axes: [{{name: kd, paths: ["controller.K_d[1]"], values: [300.0]}}]}}
"""
        with pytest.raises(sweep.StudyError, match=re.escape(f"setting {path!r}: a study runs "
                                                             "each mode of its estimator_modes")):
            sweep.study_from_yaml_text(text)


def test_set_scenario_value_takes_strings_for_text_fields_only():
    s = load_scenario("experiment_I")
    sweep.set_scenario_value(s, "contact", "hydroelastic")
    sweep.set_scenario_value(s, "controller.estimator_mode", "none")
    assert s.contact == "hydroelastic" and s.controller.estimator_mode == "none"
    with pytest.raises(ScenarioError, match="'contact': a text field takes a string"):
        sweep.set_scenario_value(s, "contact", 1.0)
    with pytest.raises(ScenarioError, match="'duration_s': a number field"):
        sweep.set_scenario_value(s, "duration_s", "long")
    with pytest.raises(ScenarioError, match="0 or 1"):
        sweep.set_scenario_value(s, "bottle.enabled", "yes")
    with pytest.raises(ScenarioError, match="derived parameter takes a number"):
        sweep.set_scenario_value(s, "impact_speed_m_s", "fast")


@pytest.mark.parametrize(("path", "value", "kind", "suggested"), [
    ("controller.K_d", 300.0, "a list", "controller.K_d[0]"),
    ("board.pitch.sinusoids", 3.0, "a list", "board.pitch.sinusoids[0].amplitude_deg"),
    ("board.pitch", 2.0, "a section (AxisProfile)", "board.pitch.offset_deg"),
    ("controller", "none", "a section (ControllerScenario)", "controller.estimator_mode"),
])
def test_setting_a_list_or_a_section_names_a_path_that_works(path, value, kind, suggested):
    # `--set controller.K_d=300` names the whole list: the error says so and gives a path
    # to one value in it, which is then accepted with the same value.
    s = load_scenario("experiment_II")
    shown = f"{value:g}" if isinstance(value, float) else value
    with pytest.raises(ScenarioError, match=re.escape(
            f"setting {path!r}: the field is {kind}") + ".*" + re.escape(
            f"e.g. {suggested}={shown}")):
        sweep.set_scenario_value(s, path, value)
    sweep.set_scenario_value(s, suggested, value)
    obj = s
    for part in re.findall(r"\w+|\[\d+\]", suggested):
        obj = obj[int(part[1:-1])] if part.startswith("[") else getattr(obj, part)
    assert obj == value


def test_study_set_with_strings_reaches_the_runs_and_bad_values_are_named():
    spec_text = """
name: pads
base: experiment_I
set: {contact: hydroelastic, robot_variant: rigid}
estimator_modes: [logic]
bisection:
  - {name: speed, parameter: impact_speed_m_s, low: 0.5, high: 1.5}
"""
    spec = sweep.study_from_yaml_text(spec_text)
    run = sweep.bisection_run(spec, spec.bisection[0], "logic", 1.0)
    assert ("contact", "hydroelastic") in run.settings
    s = sweep.scenario_for_run(run)
    assert (s.contact, s.robot_variant) == ("hydroelastic", "rigid")
    for bad, message in (("contact: soft", "contact must be one of point, hydroelastic"),
                         ("contact: [1]", "set.contact must be a number or a string"),
                         ("duration_s: long", "'duration_s': a number field")):
        text = spec_text.replace("contact: hydroelastic", bad)
        with pytest.raises(sweep.StudyError, match=re.escape(message)):
            sweep.study_from_yaml_text(text)


def test_run_ids_of_a_committed_study_are_unchanged():
    """A rerun resumes: the committed impact_threshold runs' ids come out of the spec again."""
    spec = sweep.load_study("impact_threshold")
    (b,) = spec.bisection
    rows = list(csv.DictReader(open(DOCS_STUDIES / "impact_threshold" / "runs.csv")))
    assert len(rows) > 10
    for row in rows:
        run = sweep.bisection_run(spec, b, row["mode"], float(row["impact_speed_m_s"]))
        assert run.run_id == row["run_id"]


def test_monte_carlo_draws_are_seeded_per_sample():
    spec = sweep.load_study("robustness")
    mc = spec.monte_carlo
    a = sweep.monte_carlo_draws(mc)
    assert a == sweep.monte_carlo_draws(mc)
    short = sweep.monte_carlo_draws(type(mc)(**{**mc.__dict__, "samples": 3}))
    assert short == a[:3]  # a sample does not depend on how many there are
    latency = [dict(d)["sensors.latency_s"] for d in a]
    assert set(latency) <= {0.001, 0.002, 0.003, 0.004, 0.005}
    mass = np.array([dict(d)["controller.mass_error"] for d in a])
    assert np.all(np.abs(mass) <= 0.2)


def test_bisector_finds_the_threshold():
    b = sweep.Bisection(name="b", parameter="x", low=0.0, high=10.0, tolerance=0.01,
                        max_iterations=30)
    bis = sweep.Bisector(b)
    runs = 0
    while values := bis.next_values():
        for v in values:
            bis.record(v, v <= math.pi)
            runs += 1
    assert bis.status == "done"
    assert bis.threshold <= math.pi < bis.hi and bis.hi - bis.threshold <= 0.01
    assert runs == 2 + bis.iterations
    below = sweep.Bisector(b)
    for v in below.next_values():
        below.record(v, False)
    assert below.status == "below_range" and below.threshold is None and not below.next_values()



def test_threshold_table_says_which_survivors_recovered():
    """A bisection's table names the run at the threshold that stood without recovering
    (``threshold_recovery_time_s`` None) and the largest value that did recover."""
    spec = sweep.load_study("impact_threshold_ci")  # bracket 0.3 / 3.0 m/s, one midpoint
    b = spec.bisection[0]
    mid = 0.5 * (b.low + b.high)

    def row(v, mode, success, recovery):
        return {"group": b.name, "mode": mode, b.parameter: v, "status": "ok",
                "success": int(success), "recovery_time_s": recovery}

    rows = [row(b.low, "logic", True, 1.2), row(mid, "logic", True, None),
            row(b.high, "logic", False, None),
            row(b.low, "none", True, 0.9), row(mid, "none", True, 2.5),
            row(b.high, "none", False, None)]
    table = {e["mode"]: e for e in sweep.bisection_summary(spec, rows)}
    assert table["logic"]["threshold"] == mid
    assert table["logic"]["threshold_recovery_time_s"] is None
    assert (table["logic"]["largest_recovered"], table["logic"]["largest_recovered_time_s"]) \
        == (b.low, 1.2)
    assert table["none"]["threshold_recovery_time_s"] == 2.5
    assert (table["none"]["largest_recovered"], table["none"]["largest_recovered_time_s"]) \
        == (mid, 2.5)


COMMITTED_STUDIES = Path(__file__).resolve().parent.parent / "docs" / "studies"


BISECTION_STUDIES = sorted(p.parent for p in COMMITTED_STUDIES.glob("*/thresholds.csv"))


@pytest.mark.parametrize("folder", BISECTION_STUDIES, ids=lambda p: p.name)
def test_committed_threshold_tables_replay_from_their_runs(folder, tmp_path):
    """Each committed impact study's thresholds.csv is what its runs.csv gives, replayed by
    ``tools/rebuild_thresholds.py`` (the bisection re-walked on the recorded outcomes), which
    redraws thresholds.png from it."""
    copy = tmp_path / folder.name
    copy.mkdir()
    for name in ("study.json", "runs.csv", "thresholds.csv"):
        shutil.copy(folder / name, copy / name)
    subprocess.run([sys.executable, str(COMMITTED_STUDIES.parent.parent / "tools"
                                        / "rebuild_thresholds.py"), str(copy)],
                   check=True, capture_output=True)
    assert (copy / "thresholds.csv").read_text() == (folder / "thresholds.csv").read_text()
    assert (copy / "thresholds.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # redrawn too


GRID_SUMMARIES = sorted(p for p in COMMITTED_STUDIES.glob("*/*_summary.csv")
                        if (p.parent / "runs.csv").is_file()
                        and "family" in p.read_text().splitlines()[0].split(","))


@pytest.mark.parametrize("summary", GRID_SUMMARIES,
                         ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_committed_grid_summaries_follow_from_their_runs(summary):
    """Each committed grid family's <family>_summary.csv (the tables docs/studies.md quotes)
    is what its runs.csv says, recounted here from the runs' success column: the runs and
    successes per mode, and per value of a second axis (or once) the largest first-axis value
    of the spec's grid with every smaller value held, and the values held above the first
    fall (for an axis that is harder at smaller values, the smallest with every larger one
    held, and the values held below the first fall)."""
    folder = summary.parent
    spec = json.loads((folder / "study.json").read_text())
    family = summary.name[: -len("_summary.csv")]
    axes = next(f["axes"] for f in spec["grid"] if f["name"] == family)
    runs = [r for r in csv.DictReader(open(folder / "runs.csv")) if r["group"] == family]
    a0 = axes[0]["name"]
    smaller = axes[0].get("harder", "larger") == "smaller"
    easiest_first = sorted(axes[0]["values"], reverse=smaller)
    stem, past = (("smallest_held", "held_below_first_fall") if smaller
                  else ("largest_held", "held_above_first_fall"))

    def held(rows, value):
        return any(float(r[a0]) == value and r["success"] == "1" for r in rows)

    def largest_held(rows):
        best = ""
        for v in easiest_first:
            if not held(rows, v):
                break
            best = str(float(v))
        return best

    for row in csv.DictReader(open(summary)):
        mine = [r for r in runs if r["mode"] == row["mode"]]
        assert int(row["runs"]) == len(mine)
        assert int(row["successes"]) == sum(r["success"] == "1" for r in mine)
        assert int(row["errors"]) == sum(r["status"] != "ok" for r in mine)
        if len(axes) == 1:
            assert row[f"{stem}_{a0}"] == largest_held(mine)
            values = easiest_first
            first_fall = next((i for i, v in enumerate(values) if not held(mine, v)), len(values))
            above = [v for v in values[first_fall:] if held(mine, v)]
            assert [float(v) for v in row[past].split()] == above
        else:
            a1 = axes[1]["name"]
            for v1 in axes[1]["values"]:
                key = next(k for k in row if k.startswith(f"{stem}_{a0}_at_{a1}=")
                           and float(k.split("=")[-1]) == v1)
                assert row[key] == largest_held([r for r in mine if float(r[a1]) == v1])


@pytest.mark.parametrize("held, expected", [
    ({1, 2, 3}, []),  # one threshold
    (set(), []),  # nothing held: no value above the first fall held either
    ({1, 2, 3, 4, 5, 6}, []),
    ({1, 2, 4}, [4]),  # an island above the first fall
    ({2, 3, 6}, [2, 3, 6]),  # the smallest fell
])
def test_held_above_first_fall_lists_the_values_held_beyond_the_first_failure(held, expected):
    values = [6.0, 1.0, 3.0, 2.0, 5.0, 4.0]  # any order
    success = {v: v in held for v in values}
    assert sweep.held_above_first_fall(values, success) == expected


@pytest.mark.parametrize("held, expected", [
    ({0.2, 0.3, 0.5, 1.0}, []),  # one threshold: everything slipperier than 0.2 fell
    ({0.5, 1.0, 0.2}, [0.2]),  # 0.3 fell, 0.2 held below it
    ({0.3, 0.5}, [0.5, 0.3]),  # the easiest, 1.0, fell; listed from the easiest
])
def test_held_below_first_fall_for_an_axis_harder_at_smaller_values(held, expected):
    values = [0.15, 1.0, 0.3, 0.2, 0.5]  # any order
    success = {v: v in held for v in values}
    assert sweep.held_above_first_fall(values, success, harder="smaller") == expected


def test_an_axis_harder_at_smaller_values_is_summarised_the_other_way(tmp_path):
    spec = sweep.study_from_yaml_text(FAULTY_SPEC.replace(
        "values: [1, 2, 3, 4, 5, 6]", "values: [1, 2, 3, 4, 5, 6]\n        harder: smaller"))
    assert spec.grid[0].axes[0].harder == "smaller"
    # 6-4 held, 3 fell, 2 held, 1 fell: the smallest held with every larger one is 4
    rows = [{"group": "g", "mode": "logic", "rate": float(v), "status": "ok",
             "success": v not in (1, 3), "waist_pitch_span_deg": 1.0,
             "est_rms_error_deg": 0.1} for v in (1, 2, 3, 4, 5, 6)]
    paths = sweep._summarise_grid(spec, spec.grid[0], rows, tmp_path)
    summary = list(csv.DictReader(open(tmp_path / "g_summary.csv")))
    assert summary[0]["smallest_held_rate"] == "4.0"
    assert summary[0]["held_below_first_fall"] == "2"
    assert "largest_held_rate" not in summary[0]
    assert tmp_path / "g_smallest_held.png" in paths
    with pytest.raises(sweep.StudyError, match=r"grid\[0\].axes\[0\].harder must be one of "
                       "larger, smaller"):
        sweep.study_from_yaml_text(FAULTY_SPEC.replace(
            "values: [1, 2, 3, 4, 5, 6]", "values: [1, 2, 3, 4, 5, 6]\n        harder: up"))
    two_axes = FAULTY_SPEC + """      - name: period
        values: [2.0, 3.0]
        paths: ["board.pitch.sinusoids[0].period_s"]
        harder: smaller
"""
    with pytest.raises(sweep.StudyError, match=r"axes\[1\].harder: only a grid's first axis"):
        sweep.study_from_yaml_text(two_axes)


@pytest.mark.parametrize("v, text", [(0.0043, "0.0043"), (0.158, "0.16"), (3.21, "3.2"),
                                     (-12.0, "-12.0")])
def test_heatmap_cells_keep_two_digits_of_small_values(v, text):
    assert sweep._cell_text(v) == text  # a 4 mm foot slip in metres would read "0.0" at .1f


def test_a_one_axis_impact_grid_plots_recovery_time_and_names_the_island(tmp_path):
    spec = sweep.study_from_yaml_text(FAULTY_SPEC)
    # Runs as study_rows gives them: 1-3 held (3 without recovering), 4 fell, 5 held.
    rows = [{"group": "g", "mode": "logic", "rate": float(v), "status": "ok",
             "success": v != 4, "recovery_time_s": {1: 0.8, 2: 1.1}.get(v),
             "waist_pitch_span_deg": 1.0, "est_rms_error_deg": 0.1} for v in (1, 2, 3, 4, 5)]
    paths = sweep._summarise_grid(spec, spec.grid[0], rows, tmp_path)
    assert tmp_path / "g_recovery_time_s.png" in paths
    summary = list(csv.DictReader(open(tmp_path / "g_summary.csv")))
    assert summary[0]["largest_held_rate"] == "3.0"
    assert summary[0]["held_above_first_fall"] == "5"
    for r in rows:
        r["recovery_time_s"] = None  # a study without recovery times draws no such plot
    other = tmp_path / "no_recovery"
    other.mkdir()
    assert other / "g_recovery_time_s.png" not in sweep._summarise_grid(
        spec, spec.grid[0], rows, other)
    assert not (other / "g_recovery_time_s.png").exists()


def test_one_axis_curves_spanning_more_than_20x_get_a_log_axis(tmp_path, monkeypatch):
    """An estimate error of 0.01 deg beside a fall's 20 deg (2000x) is drawn on a log axis;
    a waist span of 1-4 deg (4x) on a linear one."""
    from slopebal_drake import plotting

    scales = {}

    def keep_scale(fig, path):
        scales[Path(path).name] = fig.axes[0].get_yscale()
        plotting.plt.close(fig)

    monkeypatch.setattr(plotting, "save", keep_scale)
    spec = sweep.study_from_yaml_text(FAULTY_SPEC)
    rows = [{"group": "g", "mode": "logic", "rate": float(v), "status": "ok",
             "success": v < 4, "waist_pitch_span_deg": float(v),
             "est_rms_error_deg": 0.01 if v < 4 else 20.0} for v in (1, 2, 3, 4)]
    sweep._summarise_grid(spec, spec.grid[0], rows, tmp_path)
    assert scales["g_est_rms_error_deg.png"] == "log"
    assert scales["g_waist_pitch_span_deg.png"] == "linear"


# ---- the runner: faults and resumption (no simulation) ------------------------------------
def _results(out: Path) -> dict:
    return {r["params"]["rate"]: r for r in sweep.load_results(out).values()}


def test_a_local_study_takes_no_fixed_port(tmp_path, worker_env, recwarn):
    """With Dask's default dashboard port 8787 taken (by another study, or the user's own
    dashboard) a local study still runs, on a free port, without distributed's warning."""
    import socket

    spec = sweep.study_from_yaml_text(FAULTY_SPEC.replace("[1, 2, 3, 4, 5, 6]", "[1, 4]"))
    with socket.socket() as taken:
        try:
            taken.bind(("127.0.0.1", 8787))
            taken.listen()
        except OSError:
            pass  # taken already: the case this test is about
        outcome = sweep.run_study(spec, tmp_path / "out", workers=1, run_fn=fake_run,
                                  progress=False)
    assert sorted(_results(tmp_path / "out")) == [1, 4] and not outcome.failed
    assert not [w for w in recwarn if "already in use" in str(w.message)]


def test_failures_are_recorded_and_rerun_completes_only_the_missing(tmp_path, worker_env):
    spec = sweep.study_from_yaml_text(FAULTY_SPEC)
    out = tmp_path / "out"
    outcome = sweep.run_study(spec, out, workers=2, run_fn=fake_run, progress=False)
    results = _results(out)
    assert sorted(results) == [1, 2, 3, 4, 5, 6]  # every run recorded
    for rate in (1, 4, 5, 6):
        assert results[rate]["status"] == "ok"
        assert results[rate]["metrics"]["waist_pitch_span_deg"] == rate
    assert results[2]["status"] == "error"
    assert results[2]["error"] == "RuntimeError: injected failure"
    assert "fake_run" in results[2]["traceback"]
    assert results[3]["status"] == "error"
    assert "worker process died" in results[3]["error"]
    assert "KilledWorker" in results[3]["error"]
    assert sorted(outcome.failed) == sorted([results[2]["run_id"], results[3]["run_id"]])
    executed = _executions(worker_env)
    # The crashing run was tried 1 + crash_retries times; every other run ran exactly once.
    assert executed.count(results[3]["run_id"].split(".")[0]) == 2
    for rate in (1, 2, 4, 5, 6):
        assert executed.count(results[rate]["run_id"].split(".")[0]) == 1
    rows = list(csv.DictReader(open(out / "runs.csv")))
    assert len(rows) == 6 and {r["status"] for r in rows} == {"ok", "error"}
    assert (out / "g_summary.csv").is_file() and (out / "g_success.png").is_file()
    summary = list(csv.DictReader(open(out / "g_summary.csv")))
    assert summary[0]["largest_held_rate"] == "1.0"  # 2 failed
    assert summary[0]["held_above_first_fall"] == "4"  # 2 and 3 errors, 4 held, 5 and 6 fell

    # Re-run after losing two finished results: only those two run again.
    for rate in (4, 6):
        sweep.run_path(out, results[rate]["run_id"]).unlink()
    for marker in worker_env.iterdir():
        marker.unlink()
    again = sweep.run_study(spec, out, workers=2, run_fn=fake_run, progress=False)
    assert sorted(again.ran) == sorted([results[4]["run_id"], results[6]["run_id"]])
    assert len(again.skipped) == 4
    assert sorted(_executions(worker_env)) == sorted(
        results[r]["run_id"].split(".")[0] for r in (4, 6))
    assert sorted(_results(out)) == [1, 2, 3, 4, 5, 6]



def test_a_changed_spec_rerun_into_the_same_folder_tables_only_its_own_runs(tmp_path,
                                                                              worker_env):
    # The first spec's results stay on disk (running it again resumes them) but a changed
    # spec (here its duration, so every run id changes) must not count them in its tables.
    first = sweep.study_from_yaml_text(FAULTY_SPEC.replace("[1, 2, 3, 4, 5, 6]", "[1, 4]"))
    changed = sweep.study_from_yaml_text(
        FAULTY_SPEC.replace("[1, 2, 3, 4, 5, 6]", "[1, 4]") + "duration_s: 0.5\n")
    out = tmp_path / "out"
    sweep.run_study(first, out, workers=1, run_fn=fake_run, progress=False)
    old_ids = set(sweep.load_results(out))
    again = sweep.run_study(changed, out, workers=1, run_fn=fake_run, progress=False)
    assert len(again.ran) == 2 and not again.skipped and not set(again.ran) & old_ids
    rows = list(csv.DictReader(open(out / "runs.csv")))
    assert sorted(r["run_id"] for r in rows) == sorted(again.ran)
    summary = list(csv.DictReader(open(out / "g_summary.csv")))
    assert [int(r["runs"]) for r in summary] == [2]
    assert sorted(sweep.stale_runs(changed, out)) == sorted(old_ids)
    assert len(sweep.load_results(out)) == 4  # nothing deleted
    resumed = sweep.run_study(first, out, workers=1, run_fn=fake_run, progress=False)
    assert not resumed.ran and sorted(resumed.skipped) == sorted(old_ids)


def test_resuming_a_folder_with_runs_of_other_code_is_refused_then_rerun_on_request(
        tmp_path, worker_env):
    # Run ids hash the spec, not the code: a run recorded by another version of the package
    # (here its fingerprint overwritten) must not be resumed into this code's tables.
    spec = sweep.study_from_yaml_text(FAULTY_SPEC.replace("[1, 2, 3, 4, 5, 6]", "[1, 4]"))
    out = tmp_path / "out"
    first = sweep.run_study(spec, out, workers=1, run_fn=fake_run, progress=False)
    assert len(first.ran) == 2
    records = sweep.load_results(out)
    assert {rec["code"] for rec in records.values()} == {sweep.code_fingerprint()}
    old_id = sorted(records)[0]
    path = sweep.run_path(out, old_id)
    path.write_text(json.dumps({**records[old_id], "code": "0" * 12}))
    before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(sweep.OtherCodeError, match=r"1 run\(s\) of study 'faulty' made by other"):
        sweep.run_study(spec, out, workers=1, run_fn=fake_run, progress=False)
    assert {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    again = sweep.run_study(spec, out, workers=1, run_fn=fake_run, progress=False,
                            rerun_stale=True)
    assert again.ran == [old_id] and len(again.skipped) == 1
    assert sweep.load_results(out)[old_id]["code"] == sweep.code_fingerprint()
    aside = out / "runs" / sweep.OTHER_CODE_DIR / path.name
    assert json.loads(aside.read_text())["code"] == "0" * 12  # kept, out of the tables
    assert not sweep.other_code_runs(spec, out)


def test_the_code_fingerprint_covers_the_package_source_and_the_models(tmp_path, monkeypatch):
    here = sweep.code_fingerprint()
    assert re.fullmatch(r"[0-9a-f]{12}", here)
    models = tmp_path / "models"
    models.mkdir()
    from slopebal_drake.paths import models_dir
    for p in models_dir().iterdir():
        if p.is_file():
            (models / p.name).write_bytes(p.read_bytes())
    monkeypatch.setattr("slopebal_drake.paths.models_dir", lambda: models)
    sweep.code_fingerprint.cache_clear()
    try:
        assert sweep.code_fingerprint() == here  # the same files: the same fingerprint
        urdf = models / "coman_like.urdf"
        urdf.write_text(urdf.read_text().replace("<robot", "<!-- edited -->\n<robot", 1))
        sweep.code_fingerprint.cache_clear()
        assert sweep.code_fingerprint() != here
    finally:
        sweep.code_fingerprint.cache_clear()


def test_a_bisection_run_belongs_to_its_spec_at_any_value_and_not_to_a_changed_one():
    spec = sweep.load_study("impact_threshold_ci")
    b = spec.bisection[0]
    run = sweep.bisection_run(spec, b, "logic", 0.8125)  # a midpoint, not a bracket end
    rec = {"run_id": run.run_id, "study": spec.name, "group": b.name, "mode": "logic",
           "params": dict(run.params)}
    assert sweep.belongs_to(spec, rec)
    assert not sweep.belongs_to(spec, {**rec, "mode": "imu_pi"})  # a mode it does not run
    longer = dataclasses.replace(spec, duration_s=9.0)
    assert not sweep.belongs_to(longer, rec)


def marked_run(run):
    """A stand-in for a simulation: leaves a marker per execution (so a test counts the runs
    that really ran, not their wall time) and takes 0.05 s of its thread's CPU time."""
    marker_dir = Path(os.environ[MARKERS_ENV])
    (marker_dir / f"{run.run_id}.{os.getpid()}.{time.time_ns()}").write_text("")
    end = time.thread_time() + 0.05
    while time.thread_time() < end:
        pass
    return {"metrics": {"success": True}, "log": {}}


def test_measure_speedup_times_each_worker_count_from_a_clean_folder(tmp_path, worker_env):
    spec = sweep.study_from_yaml_text(FAULTY_SPEC.replace("[1, 2, 3, 4, 5, 6]", "[1, 4]"))
    stale = tmp_path / "workers_1" / "runs"
    stale.mkdir(parents=True)
    (stale / "left_over.json").write_text("{}")
    result = sweep.measure_speedup(spec, tmp_path, workers=(1, 2), run_fn=marked_run)
    assert json.loads((tmp_path / "speedup.json").read_text()) == result
    assert result["runs"] == 2 and result["failed"] == {"1": 0, "2": 0}
    # every run of each timing ran (the stale folder was removed, nothing skipped): 2 x 2
    assert len(list(worker_env.iterdir())) == 4
    for n in (1, 2):
        records = list((tmp_path / f"workers_{n}" / "runs").glob("*.json"))
        assert len(records) == 2
        walls = [json.loads(r.read_text())["wall_s"] for r in records]
        assert math.isclose(result["run_wall_s_mean"][str(n)], sum(walls) / 2)
    wall = result["wall_s"]
    assert result["speedup"]["1"] == 1.0
    assert math.isclose(result["speedup"]["2"], wall["1"] / wall["2"])


def test_measure_speedup_repeats_alternate_the_counts_and_report_medians(tmp_path, worker_env):
    spec = sweep.study_from_yaml_text(FAULTY_SPEC.replace("[1, 2, 3, 4, 5, 6]", "[1, 4]"))
    result = sweep.measure_speedup(spec, tmp_path, workers=(1, 2), repeats=3, run_fn=marked_run)
    assert result["repeats"] == 3 and result["failed"] == {"1": 0, "2": 0}
    walls = result["wall_s_repeats"]
    assert [len(walls[n]) for n in ("1", "2")] == [3, 3]
    assert len(list(worker_env.iterdir())) == 2 * 2 * 3  # every round ran both runs afresh
    ratios = [a / b for a, b in zip(walls["1"], walls["2"], strict=True)]
    for got, want in zip(result["speedup_repeats"]["2"], ratios, strict=True):
        assert math.isclose(got, want)
    assert math.isclose(result["speedup"]["2"], sorted(ratios)[1])  # median of three
    assert math.isclose(result["wall_s"]["1"], sorted(walls["1"])[1])
    assert result["speedup_repeats"]["1"] == [1.0, 1.0, 1.0]


@pytest.mark.parametrize("repeats", [0, -1, 1.5, True])
def test_measure_speedup_refuses_bad_repeats(tmp_path, repeats):
    spec = sweep.load_study("speedup")
    with pytest.raises(sweep.StudyError, match="repeats must be an integer >= 1"):
        sweep.measure_speedup(spec, tmp_path, repeats=repeats)


def test_a_worker_runs_scenarios_without_importing_matplotlib():
    # What a sweep worker imports to run a scenario (sweep.execute_run -> experiments): no
    # plotting library, which took 1.3 s of every worker's first run.
    code = ("import sys; import slopebal_drake.sweep, slopebal_drake.experiments; "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert out.strip() == "False"


def test_measure_speedup_refuses_bad_worker_counts(tmp_path):
    spec = sweep.load_study("speedup")
    with pytest.raises(sweep.StudyError, match="workers must be counts >= 1"):
        sweep.measure_speedup(spec, tmp_path, workers=(0, 2))


# ---- the shipped _ci specs, end to end on two workers --------------------------------------
def _rows(out: Path) -> list[dict]:
    return list(csv.DictReader(open(out / "runs.csv")))


@pytest.mark.parametrize("kind", ["slope", "impact"])
def test_study_metrics_count_the_ik_failures(kind):
    # A run that stands with its COM IK failing is a passive stand: the tables say how often
    # the IK held its last solution (metrics.json's ik_failures, per variant for an impact).
    s = load_scenario("experiment_I" if kind == "impact" else "experiment_II")
    counts = {"ik_failures": 8008}
    data = {"fell": False, "errors": {},
            **({"variants": {s.controller.estimator_mode: counts}} if kind == "impact"
               else counts)}
    logs = {"t": np.zeros(0)}
    out = sweep.study_metrics(s, kind, data, logs)
    assert out["ik_failures"] == 8008 and out["success"] is True


def test_envelope_ci_end_to_end(tmp_path, capsys):
    out = tmp_path / "envelope"
    assert cli_main(["sweep", "envelope_ci", "--out", str(out), "--workers", "2",
                     "--quiet"]) == 0
    rows = _rows(out)
    assert len(rows) == 12 and all(r["status"] == "ok" for r in rows)
    for family in ("pitch_sine", "ramp_pitch"):
        assert (out / f"{family}_summary.csv").is_file()
        for metric in sweep.GRID_METRICS:
            assert (out / f"{family}_{metric}.png").is_file()
    assert len(list((out / "runs").glob("*.json"))) == 12
    rec = json.loads(next((out / "runs").glob("pitch_sine-*.json")).read_text())
    assert set(rec["log"]) == {"t", "board_angles_deg", "alpha_filter_deg", "waist_rp_deg",
                               "p_cop_m"}
    assert len(rec["log"]["t"]) == len(rec["log"]["board_angles_deg"][0]) > 10
    # cop_x_range_m spans every F/T COP sample of the run's 20 Hz log inside the metrics window
    # (after the board's ramp-in), which samples the same channel (rounded to 1e-5 m).
    from slopebal_drake.experiments import metrics_window_start

    run = next(r for r in sweep.expand_study(sweep.load_study("envelope_ci"))
               if r.run_id == rec["run_id"])
    t = np.asarray(rec["log"]["t"])
    cop_x = np.asarray(rec["log"]["p_cop_m"][0])[t >= metrics_window_start(
        sweep.scenario_for_run(run))]
    lo, hi = rec["metrics"]["cop_x_range_m"]
    assert cop_x.size > 0 and lo - 1e-5 <= cop_x.min() <= cop_x.max() <= hi + 1e-5
    assert hi - lo > 1e-3  # the board moved the COP
    # A run that stood simulated the spec's whole duration (1 s), not to its last log sample.
    assert not rec["metrics"]["fell"] and rec["metrics"]["ik_failures"] == 0
    assert rec["metrics"]["simulated_s"] == pytest.approx(sweep.load_study("envelope_ci")
                                                          .duration_s, abs=1e-9)
    # Running the same command again runs nothing.
    capsys.readouterr()
    assert cli_main(["sweep", "envelope_ci", "--out", str(out), "--workers", "2",
                     "--quiet"]) == 0
    assert "0 run now (0 failed), 12 already done" in capsys.readouterr().out


def test_impact_threshold_ci_end_to_end(tmp_path):
    out = tmp_path / "impact"
    assert cli_main(["sweep", "impact_threshold_ci", "--out", str(out), "--workers", "2",
                     "--quiet"]) == 0
    table = list(csv.DictReader(open(out / "thresholds.csv")))
    assert [t["mode"] for t in table] == ["logic", "none"]
    rows = _rows(out)
    for t in table:
        runs = [r for r in rows if r["mode"] == t["mode"]]
        assert int(t["runs"]) == len(runs)
        assert t["status"] in ("done", "below_range", "above_range")
        if t["status"] == "done":
            assert len(runs) == 3  # the bracket and one midpoint (max_iterations: 1)
    speeds = {float(r["impact_speed_m_s"]) for r in rows}
    assert {0.3, 3.0} <= speeds
    assert {"threshold_recovery_time_s", "largest_recovered"} <= set(table[0])
    assert (out / "thresholds.png").is_file()


def test_robustness_ci_end_to_end_and_same_seed_same_results(tmp_path):
    out = tmp_path / "robustness"
    assert cli_main(["sweep", "robustness_ci", "--out", str(out), "--workers", "2",
                     "--quiet"]) == 0
    summary = list(csv.DictReader(open(out / "monte_carlo_summary.csv")))
    assert summary[0]["mode"] == "logic" and summary[0]["runs"] == "3"
    assert (out / "monte_carlo.png").is_file()
    # The same run again, in this process: identical metrics and log (the seed fixes the draws
    # and the sensor noise).
    spec = sweep.load_study("robustness_ci")
    run = sweep.expand_study(spec)[1]
    recorded = json.loads(sweep.run_path(out, run.run_id).read_text())
    again = sweep.execute_run(run)
    for key in ("realtime_factor",):
        recorded["metrics"].pop(key)
        again["metrics"].pop(key)
    assert again["metrics"] == recorded["metrics"]
    assert again["log"] == recorded["log"]
    assert recorded["settings"] == [list(x) for x in run.settings]


# ---- the robustness knobs the scenario gained for the studies -------------------------------
@pytest.mark.parametrize("text, field", [
    ("sensors: {latency_s: 0.0015}", "sensors.latency_s"),
    ("sensors: {latency_s: 0.06}", "sensors.latency_s"),
    ("sensors: {latency_s: -0.001}", "sensors.latency_s"),
    ("sensors: {latency_signals: 'ft,gps'}", "sensors.latency_signals"),
    ("sensors: {latency_signals: 'ft,ft'}", "sensors.latency_signals"),
    ("sensors: {latency_signals: ''}", "sensors.latency_signals"),
    ("controller: {ik_newton_tol: 0.001}", "controller.ik_newton_tol"),
    ("controller: {ik_newton_tol: 0.0}", "controller.ik_newton_tol"),
    ("controller: {ik_newton_tol: .nan}", "controller.ik_newton_tol"),
    ("controller: {ik_velocity: forward_difference}", "controller.ik_velocity"),
    ("controller: {ik_velocity_cutoff_hz: 500.0}", "controller.ik_velocity_cutoff_hz"),
    ("controller: {ik_velocity_cutoff_hz: 0.0}", "controller.ik_velocity_cutoff_hz"),
    ("controller: {mass_error: 0.6}", "controller.mass_error"),
    ("controller: {estimator_mode: imu_pid}", "controller.estimator_mode"),
])
def test_new_scenario_fields_are_validated(text, field):
    from slopebal_drake.scenario import scenario_from_yaml_text

    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        scenario_from_yaml_text(text)
    assert scenario_from_yaml_text("controller: {estimator_mode: cop_integral}")


def test_mass_error_and_latency_reach_the_diagram():
    from slopebal_drake.diagram import build_diagram

    s = load_scenario("flat_balance")
    nominal = build_diagram(s).controller.params.admittance.m
    s.controller.mass_error = 0.2
    s.sensors.latency_s = 0.004
    s.controller.ik_newton_tol = 1e-10
    s.controller.ik_velocity = "lowpass"
    s.controller.ik_velocity_cutoff_hz = 7.0
    loop = build_diagram(s)
    assert loop.controller.params.admittance.m == pytest.approx(1.2 * nominal)
    assert loop.controller.ik.params.newton_tol == 1e-10
    assert loop.controller.ik.params.velocity == "lowpass"
    assert loop.controller.ik.params.velocity_cutoff_hz == 7.0
    delay = loop.diagram.GetSubsystemByName("sensor_latency")
    assert delay.steps == 4


@pytest.mark.parametrize("signals, delayed", [
    ("ft", ["wrench_left", "wrench_right"]),
    ("imu, encoders", ["imu_orientation", "q"]),
    ("ft,imu,encoders", ["imu_orientation", "q", "wrench_left", "wrench_right"]),
])
def test_the_latency_delays_only_the_sensors_it_lists(signals, delayed):
    """The SensorDelay carries the listed sensors' signals, and the controller reads the others
    straight from their sensors."""
    from slopebal_drake.diagram import build_diagram

    s = load_scenario("flat_balance")
    s.sensors.latency_s = 0.003
    s.sensors.latency_signals = signals
    loop = build_diagram(s)
    delay = loop.diagram.GetSubsystemByName("sensor_latency")
    names = sorted(delay.get_input_port(i).get_name() for i in range(delay.num_input_ports()))
    assert names == delayed
    ctrl = loop.controller.diagram
    feeding = {}
    for dst, src in loop.diagram.connection_map().items():  # input <- output
        system, port = dst
        if system is ctrl:
            feeding[ctrl.get_input_port(port).get_name()] = src[0].get_name()
    sensed = ("wrench_left", "wrench_right", "imu_orientation", "q")
    assert set(sensed) <= set(feeding)
    for name in sensed:
        assert (feeding[name] == "sensor_latency") == (name in delayed), (name, feeding[name])

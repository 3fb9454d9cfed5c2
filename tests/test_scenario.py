"""Scenario files: the shipped experiments load, and every bad input is a one-line error."""

import numpy as np
import pytest

from slopebal_drake.diagram import board_profile_from_scenario
from slopebal_drake.robot.board import evaluate_profile
from slopebal_drake.scenario import (
    Scenario,
    ScenarioError,
    builtin_scenarios,
    load_scenario,
    scenario_from_yaml_text,
)


def test_shipped_experiments_load():
    """The three experiments ship with the package and load as typed scenarios."""
    names = builtin_scenarios()
    for name in ("experiment_I", "experiment_II", "experiment_III"):
        assert name in names
        assert isinstance(load_scenario(name), Scenario)


def test_experiment_II_is_the_papers_profile():
    """Exp. II: pitch from 0 to -14 deg and back, period 2.8 s, >= 4 periods after ramp-in."""
    s = load_scenario("experiment_II")
    (sin,) = s.board.pitch.sinusoids
    start = s.board.pitch.offset_deg + sin.amplitude_deg * 1.0  # phase 90 deg: sin = 1 at t=0
    lowest = s.board.pitch.offset_deg - sin.amplitude_deg
    assert sin.phase_deg == 90.0 and start == pytest.approx(0.0) and lowest == pytest.approx(-14)
    assert sin.period_s == 2.8
    assert (s.duration_s - s.board.start_s - s.board.ramp_in_s) / sin.period_s >= 4


def test_experiment_I_impact_speed_is_the_papers():
    """Exp. I: 5 kg, 0.75 m, 25 deg release, 5 deg at impact: about 1.15 m/s."""
    import math

    im = load_scenario("experiment_I").impact
    g = 9.81
    v = math.sqrt(2 * g * im.length_m * (math.cos(math.radians(im.impact_angle_deg))
                                         - math.cos(math.radians(im.release_angle_deg))))
    assert im.mass_kg == 5.0 and v == pytest.approx(1.15, abs=0.01)


BAD_CASES = [
    ("foo: 1", "foo"),
    ("duration_s: -1", "duration_s"),
    ("duration_s: 0", "duration_s"),
    ("duration_s: .nan", "duration_s"),
    ("duration_s: .inf", "duration_s"),
    ("seed: 1.5", "seed"),
    ("robot_variant: soft", "robot_variant"),
    ("contact: mesh", "contact"),
    ("time_step_s: 0.01", "time_step_s"),
    ("controller: {K_d: hello}", "controller.K_d"),
    ("controller: {K_d: [225, 0]}", "controller.K_d[1]"),
    ("controller: {B_d: [-1, 50]}", "controller.B_d[0]"),
    ("controller: {K_s: [100, 600]}", "controller.K_d[0]"),
    ("controller: {K_s: [2000, -5]}", "controller.K_s[1]"),
    ("controller: {filter_cutoff_hz: 500}", "controller.filter_cutoff_hz"),
    ("controller: {filter_cutoff_hz: 0}", "controller.filter_cutoff_hz"),
    ("controller: {period_s: 0}", "controller.period_s"),
    ("controller: {estimator_mode: magic}", "controller.estimator_mode"),
    ("controller: {sag_compensation: {gain: 1.2}}",
     "controller.sag_compensation.gain must be in [0, 1] (got 1.2)"),
    ("controller: {sag_compensation: {time_constant_s: 0.0}}",
     "controller.sag_compensation.time_constant_s"),
    ("robot_variant: rigid\ncontroller: {compliant: false, sag_compensation: {enabled: true}}",
     "controller.sag_compensation.enabled must be false for robot_variant 'rigid'"),
    ("controller: {cop_region: [-0.07, 0.10, -0.09, 0.09]}", "controller.cop_region"),
    ("controller: {cop_region: [-0.03, 0.14, -0.09, 0.09]}", "controller.cop_region"),
    ("controller: {cop_region: [-0.03, 0.10, -0.13, 0.09]}", "controller.cop_region"),
    ("board: {pitch: {offset_deg: 40}}", "board.pitch"),
    ("board: {roll: {sinusoids: [{amplitude_deg: 20}, {amplitude_deg: 15}]}}", "board.roll"),
    ("board: {pitch: {sinusoids: [{period_s: 0}]}}", "board.pitch.sinusoids[0].period_s"),
    # The sinusoids ride on the ramp (board.evaluate_profile adds them): 20 + 12 > 30, and a
    # ramp_to of 0 (no ramp) does not hide a 35 deg sinusoid.
    ("board: {pitch: {ramp_to_deg: 20, sinusoids: [{amplitude_deg: 12}]}}",
     "board.pitch: peak angle 32 deg"),
    ("board: {pitch: {ramp_to_deg: 0, sinusoids: [{amplitude_deg: 35}]}}",
     "board.pitch: peak angle 35 deg"),
    ("board: {roll: {offset_deg: 20, ramp_to_deg: 15}}", "board.roll: peak angle 35 deg"),
    # with no start delay and no ramp-in the profile is in full at t = 0: 2 deg + 3 sin(30 deg)
    ("board: {start_s: 0.0, ramp_in_s: 0.0, pitch: {offset_deg: 2.0, sinusoids: "
     "[{amplitude_deg: 3.0, phase_deg: 30.0}]}}", "board: the board starts tilted (pitch 3.5 deg"),
    ("board: {pitch: {sinusoids: [{amplitude_deg: x}]}}",
     "board.pitch.sinusoids[0].amplitude_deg"),
    ("board: {friction: 0.0}", "board.friction must be in (0, 1.5] (got 0.0)"),
    ("board: {friction: 1.6}", "board.friction must be in (0, 1.5]"),
    ("board: {friction: -0.2}", "board.friction"),
    ("impact: 3", "impact"),
    ("impact: {mass_kg: 0}", "impact.mass_kg"),
    ("impact: {direction: up}", "impact.direction"),
    ("impact: {release_angle_deg: 4}", "impact.release_angle_deg"),
    ("impact: {enabled: 3}", "impact.enabled"),
    ("bottle: {height_m: -0.2}", "bottle.height_m"),
    ("sensors: {deflection_std_rad: -0.001}", "sensors.deflection_std_rad"),
    ("sensors: {deflection_std_rad: 0.001}",
     "sensors.deflection_std_rad needs controller.sag_compensation.enabled = true"),
    ("compare_estimator_modes: [logic, magic]", "compare_estimator_modes[1]"),
    ("compare_estimator_modes: [logic, none, logic]", "compare_estimator_modes[2]: 'logic' is "
     "listed twice"),
    ("compare_estimator_modes: [logic, none]", "compare_estimator_modes lists 2 modes, but "
     "only an impact scenario"),
    ("spring_scale: {legs: 25}\ncontroller: {compliant: false}", "spring_scale.legs"),
    ("spring_scale: {arms: 0}\ncontroller: {compliant: false}", "spring_scale.arms"),
    ("spring_scale: {spine: 2}", "spine"),
    ("robot_variant: rigid\nspring_scale: {waist: 2}\ncontroller: {compliant: false}",
     "spring_scale.waist"),
    ("spring_scale: {legs: 2}", "spring_scale.legs"),  # eq. (12) needs a K_s for such springs
    ("impact: {target_height_m: 0.2}", "impact.target_height_m must be in [0.3, 0.95] m"),
    ("impact: {target_height_m: 1.0}", "impact.target_height_m"),
    ("bottle: {radius_m: 0.07}", "bottle.radius_m must be in (0, 0.06] m"),
    ("sensors: {ft_force_bias_n: [1.0, 2.0]}", "sensors.ft_force_bias_n must be a list of 3"),
    ("sensors: {imu_bias_rad: [0.0]}", "sensors.imu_bias_rad must be a list of 3"),
    ("controller: {cop_region: [-0.03, 0.1, -0.09]}", "controller.cop_region must be [x-, x+"),
    ("controller: 3", "controller must be a mapping"),
    ("faults: [{signal: q, kind: nan, start_s: 1.0, seed: -1}]", "faults[0].seed must be >= 0"),
    ("duration_s: [1", "not valid YAML"),
]


@pytest.mark.parametrize("text, field", BAD_CASES, ids=[c[1] for c in BAD_CASES])
def test_bad_scenario_is_one_line_error_naming_field(text, field):
    """Each bad value is a ScenarioError whose single-line message names the field."""
    with pytest.raises(ScenarioError) as info:
        scenario_from_yaml_text(text)
    message = str(info.value)
    assert "\n" not in message
    assert field in message


def test_an_exponent_without_a_decimal_point_is_refused_saying_how_to_write_it():
    """PyYAML reads 1e-3 as text: the message says so; 1.0e-3 loads as the number."""
    with pytest.raises(ScenarioError, match=r"got '1e-3'; YAML reads 1e-3 as text: write "
                                            r"1\.0e-3\)"):
        scenario_from_yaml_text("controller: {period_s: 1e-3}")
    assert scenario_from_yaml_text("controller: {period_s: 1.0e-3}").controller.period_s == 1e-3


def test_an_unsigned_exponent_is_refused_saying_how_to_write_it():
    """PyYAML reads 1.0e12 as text too (its exponent needs a sign): 1.0e+12 is the number."""
    with pytest.raises(ScenarioError, match=r"got '1\.0e12'; YAML reads 1\.0e12 as text: write "
                                            r"1\.0e\+12\)"):
        scenario_from_yaml_text("board: {start_s: 1.0e12}")
    assert scenario_from_yaml_text("board: {start_s: 1.0e+2}").board.start_s == 100.0


def test_a_quoted_number_is_refused_saying_to_drop_the_quotes():
    with pytest.raises(ScenarioError, match=r"duration_s must be a number \(got '5'; write the "
                                            r"number without quotes\)"):
        scenario_from_yaml_text("duration_s: '5'")


def test_unknown_scenario_name_lists_the_choices():
    """An unknown experiment name names the shipped ones."""
    with pytest.raises(ScenarioError, match="experiment_II"):
        load_scenario("experiment_IV")


def test_missing_file_is_reported(tmp_path):
    """A missing YAML path is a ScenarioError, not an OSError."""
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nope.yaml")


def test_file_errors_name_the_file(tmp_path):
    """Errors from a file carry its name."""
    path = tmp_path / "mine.yaml"
    path.write_text("controller: {K_d: [1, 2, 3]}\n")
    with pytest.raises(ScenarioError, match="mine.yaml: controller.K_d"):
        load_scenario(path)


def test_spring_scale_loads_for_the_stiff_formula_and_an_explicit_K_s():
    """Scaled springs are accepted with eq. (13), or with eq. (12) given its own K_s."""
    s = scenario_from_yaml_text("spring_scale: {legs: 8, waist: 8}\ncontroller: {compliant: false}")
    assert (s.spring_scale.legs, s.spring_scale.waist, s.spring_scale.arms) == (8.0, 8.0, 1.0)
    s = scenario_from_yaml_text("spring_scale: {legs: 2}\ncontroller: {K_s: [17810, 1336]}")
    assert s.spring_scale.legs == 2.0


def test_the_support_polygon_and_firm_region_are_the_same_everywhere():
    # Four places hold these numbers (the foot geometry, the scenario's bounds check, the
    # estimator block's defaults, the scenario's default region); they must not drift apart.
    from slopebal_drake.robot import model
    from slopebal_drake.scenario import POLYGON_X, POLYGON_Y, ControllerScenario
    from slopebal_drake.systems import EstimatorParams

    p = EstimatorParams()
    assert POLYGON_X == pytest.approx((model.FOOT_X_MIN, model.FOOT_X_MAX))
    assert POLYGON_X == pytest.approx((p.x_cop_min, p.x_cop_max))
    half_width = model.HIP_ROLL_Y + model.FOOT_Y_HALF
    assert POLYGON_Y == pytest.approx((-half_width, half_width), abs=5e-4)  # 0.1226 -> 0.123
    assert POLYGON_Y == pytest.approx((p.y_cop_min, p.y_cop_max))
    assert ControllerScenario().cop_region == pytest.approx(
        [p.x_cop_minus, p.x_cop_plus, p.y_cop_minus, p.y_cop_plus])


def test_a_ramp_back_against_the_offset_is_bounded_by_its_corners_not_their_sum():
    # offset 20 deg, ramp_to -20 deg: the board goes from 20 deg (the offset, ramped in) to 0
    # (offset + ramp); it never reaches 40 deg, and 20 + 8 deg of sinusoid stays in range.
    s = scenario_from_yaml_text(
        "board: {pitch: {offset_deg: 20, ramp_to_deg: -20, sinusoids: [{amplitude_deg: 8}]}}")
    profile = board_profile_from_scenario(s)
    pitch = [evaluate_profile(profile, t)[1] for t in np.arange(0.0, 30.0, 0.01)]
    assert np.rad2deg(max(np.abs(pitch))) <= 28.0 + 1e-9
    assert np.rad2deg(pitch[-1]) == pytest.approx(0.0, abs=8.0 + 1e-9)  # back to 0 + sinusoid


def test_a_board_that_starts_level_may_have_no_start_delay_or_ramp_in():
    # A sinusoid at zero phase and a ramp both start at 0 deg: the robot's flat start holds.
    s = scenario_from_yaml_text("board: {start_s: 0.0, ramp_in_s: 0.0, pitch: {sinusoids: "
                                "[{amplitude_deg: 3.0}], ramp_to_deg: -5.0}}")
    np.testing.assert_allclose(evaluate_profile(board_profile_from_scenario(s), 0.0)[:2], 0.0)


def test_a_field_of_a_section_that_is_off_is_warned_about_once_by_name():
    """A value the run ignores (an impact's mass with the impact off; a nested option's field
    with the option off) gives one IgnoredSettingWarning naming the field, its value and the
    flag; the same values with the sections on give none."""
    import warnings

    from slopebal_drake.scenario import IgnoredSettingWarning

    text = ("impact: {enabled: false, mass_kg: 3.0}\n"
            "controller: {sag_compensation: {time_constant_s: 2.0}}\n")
    with pytest.warns(IgnoredSettingWarning) as record:
        s = scenario_from_yaml_text(text)
    messages = sorted(str(w.message) for w in record)
    assert len(messages) == 2
    assert messages[0].startswith("controller.sag_compensation.time_constant_s = 2.0 is set but "
                                  "controller.sag_compensation.enabled is false")
    assert messages[1].startswith("impact.mass_kg = 3.0 is set but impact.enabled is false")
    assert s.impact.mass_kg == 3.0  # a warning: the scenario still loads as written
    on = text.replace("enabled: false", "enabled: true").replace("{time_constant_s",
                                                                 "{enabled: true, time_constant_s")
    with warnings.catch_warnings():
        warnings.simplefilter("error", IgnoredSettingWarning)
        scenario_from_yaml_text(on)


@pytest.mark.parametrize("name", builtin_scenarios())
def test_shipped_scenarios_set_nothing_they_ignore(name):
    import warnings

    from slopebal_drake.scenario import IgnoredSettingWarning

    with warnings.catch_warnings():
        warnings.simplefilter("error", IgnoredSettingWarning)
        load_scenario(name)


def test_the_ik_velocity_choices_are_the_iks():
    """``scenario.py`` loads without drake, so it lists the IK's v_d modes itself: the same."""
    from slopebal_drake.scenario import IK_VELOCITY_MODES
    from slopebal_drake.systems.com_inverse_kinematics import VELOCITY_MODES

    assert IK_VELOCITY_MODES == VELOCITY_MODES

"""The closed loop on the paper's experiments, short versions, asserted on the diagram's outputs.

Each fixture runs one shipped scenario once (shortened: one board period after the ramp-in, or
the impact's first seconds) and the tests check the properties the paper reports.  The full-length
runs are ``slopebal reproduce``.
"""

import json
import math

import numpy as np
import pytest

from slopebal_drake import cli
from slopebal_drake import metrics as mt
from slopebal_drake.controller import SENSOR_INPUTS
from slopebal_drake.diagram import build_diagram
from slopebal_drake.experiments import metrics_window_start
from slopebal_drake.run import simulate
from slopebal_drake.scenario import load_scenario
from slopebal_drake.sweep import set_scenario_value

DEG = 180 / math.pi


def _short(name, duration):
    s = load_scenario(name)
    s.duration_s = duration
    return s


@pytest.fixture(scope="module")
def slope_run():
    s = _short("experiment_II", 1.0 + 1.4 + 2.8)  # start, ramp-in, one full period
    loop = build_diagram(s)
    return s, loop, simulate(loop, s.duration_s, progress=False)


@pytest.fixture(scope="module")
def surfboard_run():
    s = _short("experiment_III", 1.0 + 1.4 + 2.8)
    loop = build_diagram(s)
    return s, loop, simulate(loop, s.duration_s, progress=False)


@pytest.fixture(scope="module")
def impact_runs():
    s = _short("experiment_I_slow", 5.2)  # always_update falls at t = 4.75 s
    return s, _both_variants(s)


@pytest.mark.parametrize("direction, height", [("front", 0.80), ("front", 0.67), ("back", 0.80)])
def test_the_bob_strikes_the_torso_shells_face_at_the_target_height(direction, height):
    """Experiment I's geometry: the bob's first contact is with the torso shell's front (or
    back) face, at the scenario's target height, pushing horizontally (a vertical face, not an
    edge), the robot backward from the front and forward from the back."""
    from pydrake.systems.analysis import Simulator

    from slopebal_drake.experiments import impact_time

    s = load_scenario("experiment_I")
    s.impact.direction, s.impact.target_height_m = direction, height
    loop = build_diagram(s)
    plant = loop.plant
    simulator = Simulator(loop.diagram)
    simulator.Initialize()
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    torso = plant.GetBodyByName("torso")
    pair = {torso.index(), plant.GetBodyByName("impact_pendulum_bob").index()}
    t, contact = impact_time(s) - 0.005, None
    while contact is None and t < impact_time(s) + 0.03:
        t += 1e-3
        simulator.AdvanceTo(t)
        results = plant.get_contact_results_output_port().Eval(context)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            if {info.bodyA_index(), info.bodyB_index()} == pair:
                contact = info
    assert contact is not None, "the bob never touched the torso"
    p_WC = contact.contact_point()
    assert abs(p_WC[2] - height) < 0.005, p_WC
    n = contact.point_pair().nhat_BA_W
    assert math.degrees(math.acos(abs(n[0]) / np.linalg.norm(n))) < 5.0, n  # along x
    # Ahead of (front) or behind (back) the torso, and pushing it the other way.
    x_torso = plant.EvalBodyPoseInWorld(context, torso).translation()[0]
    sign = 1.0 if direction == "front" else -1.0
    assert sign * (p_WC[0] - x_torso) > 0.02, (p_WC, x_torso)
    # contact_force() acts on body B.
    f_torso = contact.contact_force() * (1.0 if contact.bodyB_index() == torso.index() else -1.0)
    assert sign * f_torso[0] < 0.0, f_torso


def test_impact_off_the_torso_shell_is_a_named_error():
    from slopebal_drake.scenario import ScenarioError

    s = load_scenario("experiment_I")
    s.impact.target_height_m = 0.94  # above the shell's top (0.92 m standing)
    with pytest.raises(ScenarioError, match="impact.target_height_m = 0.94 m is off the torso"):
        build_diagram(s)


def test_controller_reads_only_sensors(slope_run):
    """The controller sub-diagram's inputs are the F/T, IMU and encoder outputs, nothing else."""
    _, loop, _ = slope_run
    ctrl = loop.controller.diagram
    names = [ctrl.get_input_port(i).get_name() for i in range(ctrl.num_input_ports())]
    assert sorted(names) == sorted(SENSOR_INPUTS)
    sensors = {loop.sensors.ft, loop.sensors.imu, loop.sensors.encoders}
    connections = loop.diagram.connection_map()
    for (system, index), (src_system, _) in connections.items():
        if system is ctrl:
            assert src_system in sensors, f"controller input {index} fed by {src_system.get_name()}"


def test_ground_truth_does_not_feed_the_controller(slope_run):
    """No connection goes from the ground-truth system into the controller."""
    _, loop, _ = slope_run
    for (system, _), (src_system, _) in loop.diagram.connection_map().items():
        if system is loop.controller.diagram:
            assert src_system is not loop.sensors.ground_truth
            assert src_system is not loop.evaluation


def test_every_block_runs_at_the_scenarios_controller_period():
    """``controller.period_s`` = 2 ms reaches every block: each one's parameter ``T``, and the
    periodic update of each block with discrete state (the resultant and the compensator are
    stateless but for their fault memories)."""
    s = load_scenario("experiment_II")
    s.controller.period_s = 2e-3
    c = build_diagram(s).controller
    for name in ("resultant", "estimator", "filter", "compensator", "admittance", "ik"):
        block = getattr(c, name)
        assert block.params.T == 2e-3, name
        event = block.GetUniquePeriodicDiscreteUpdateAttribute()
        if name in ("resultant", "compensator"):
            assert event is None, name
        else:
            assert (event.period_sec(), event.offset_sec()) == (2e-3, 0.0), name


def test_experiment_II_does_not_fall(slope_run):
    """Exp. II: the robot stays up for a full period of the 14 deg, 2.8 s slope."""
    _, _, r = slope_run
    assert r.error is None
    assert not r.fell
    assert r.sim_time_s == pytest.approx(5.2, abs=1e-6)


def test_experiment_II_waist_pitch_within_papers_range(slope_run):
    """Exp. II: waist pitch within the paper's reported (-7, 3) deg."""
    s, _, r = slope_run
    m = mt.slope_metrics(r.logs, metrics_window_start(s))
    lo, hi = m["waist_pitch_range_deg"]
    assert -7.0 < lo and hi < 3.0


def test_experiment_II_cop_inside_polygon(slope_run):
    """Exp. II: the F/T-measured x_cop stays inside the support polygon (-0.06, 0.13) m."""
    s, _, r = slope_run
    m = mt.slope_metrics(r.logs, metrics_window_start(s))
    lo, hi = m["cop_x_range_m"]
    assert -0.06 < lo and hi < 0.13


def test_experiment_II_estimate_rate_matches_board(slope_run):
    """Exp. II: mean |rate| of the filtered estimate within 10 % of the true board's."""
    s, _, r = slope_run
    t = r.logs["t"]
    w = t >= metrics_window_start(s)
    true_rate = np.mean(np.abs(np.gradient(r.logs["board_angles"][1], t)[w]))
    est_rate = np.mean(np.abs(r.logs["alpha_filter_dot"][1][w]))
    assert est_rate == pytest.approx(true_rate, rel=0.10)
    # A 14 deg peak-to-peak sinusoid has a mean |rate| of 2 * 14 / 2.8 = 10 deg/s.
    assert true_rate * DEG == pytest.approx(2 * 14 / 2.8, rel=0.05)


def test_experiment_II_estimate_tracks_board(slope_run):
    """Exp. II: rms error of the filtered estimate against the true board pitch <= 1.5 deg."""
    s, _, r = slope_run
    t = r.logs["t"]
    w = t >= metrics_window_start(s)
    err = r.logs["alpha_filter"][1][w] - r.logs["board_angles"][1][w]
    assert np.sqrt(np.mean(err**2)) * DEG <= 1.5


def test_experiment_II_ik_never_fails(slope_run):
    """Exp. II: every IK solve met its tolerances (none held)."""
    _, _, r = slope_run
    assert r.logs["ik_failures"][0][-1] == 0


def test_experiment_III_does_not_fall(surfboard_run):
    """Exp. III: the robot stays up on the surfboard for one pitch period after the ramp-in."""
    _, _, r = surfboard_run
    assert r.error is None
    assert not r.fell


def test_experiment_III_bottle_stays_upright(surfboard_run):
    """Exp. III: the bottle never tilts past 20 deg nor leaves the tray."""
    _, loop, r = surfboard_run
    tilt = r.logs["bottle_tilt"][0] * DEG
    offset = r.logs["bottle_offset"][0]
    assert np.max(tilt) < 20.0
    assert np.max(offset) < loop.bottle.tray_half_size


def test_experiment_III_waist_pitch_level(surfboard_run):
    """Exp. III: waist pitch within +-4 deg."""
    s, _, r = surfboard_run
    w = r.logs["t"] >= metrics_window_start(s)
    assert np.max(np.abs(r.logs["pelvis_rpy"][1][w])) * DEG < 4.0


def test_experiment_III_waist_roll_level(surfboard_run):
    """Exp. III: waist roll within +-4 deg."""
    s, _, r = surfboard_run
    w = r.logs["t"] >= metrics_window_start(s)
    assert np.max(np.abs(r.logs["pelvis_rpy"][0][w])) * DEG < 4.0


def test_experiment_I_logic_recovers(impact_runs):
    """Exp. I (0.64 m/s): with the logic the robot recovers within 3 s of the impact."""
    s, runs = impact_runs
    r = runs["logic"]
    t_imp = _impact_time(s)
    m = mt.impact_metrics(r.logs, t_imp, r.fell)
    assert not r.fell
    assert m["recovery_time_s"] is not None and m["recovery_time_s"] <= 3.0


def test_experiment_I_logic_holds_the_estimate(impact_runs):
    """Exp. I: while the feet tilt, the logic estimate stays at the flat truth (< 0.5 deg)."""
    s, runs = impact_runs
    r = runs["logic"]
    assert np.max(np.abs(r.logs["alpha_est"])) * DEG < 0.5
    # The gate did close after the impact: the estimate was held at some point.
    after = r.logs["t"] > _impact_time(s)
    assert np.min(r.logs["gate"][0][after]) == 0.0


def test_experiment_I_always_update_takes_tilt_for_slope_and_falls(impact_runs):
    """Exp. I: without the logic the estimate follows the tilting feet away from 0 and it falls."""
    _, runs = impact_runs
    r = runs["always_update"]
    tilt = np.max(r.logs["foot_tilt"]) * DEG
    est = np.max(np.abs(r.logs["alpha_est"][1])) * DEG
    assert est > 5.0 and est == pytest.approx(tilt, rel=0.2)
    assert r.fell


def test_experiment_I_bob_push_impulse_equals_the_bobs_momentum_loss(impact_runs):
    """The impulse the bob gives the robot (the contact force summed over the plant's steps)
    equals, over the strike (5 ms before to 10 ms after the first contact), the x momentum the
    bob loses, m L cos(phi) (phi_dot_after - phi_dot_before), from the pendulum's own state;
    the rod and gravity add about m g sin(phi) x 15 ms, 3 % of it."""
    s, runs = impact_runs
    t, push = runs["logic"].logs["t"], runs["logic"].logs["bob_push"]
    k = np.flatnonzero(np.abs(push[1]) > 1e-6)[0]
    k0, k1 = k - 1, k + 2
    assert t[k1] - t[k0] == pytest.approx(0.015)
    phi = push[2][k0]
    momentum_loss = s.impact.mass_kg * s.impact.length_m * math.cos(phi) * (
        push[3][k1] - push[3][k0])
    impulse = push[1][k1] - push[1][k0]
    assert impulse < 0.0  # a strike from the front pushes the robot toward -x
    assert -impulse == pytest.approx(momentum_loss, rel=0.05)


def _strike_response(s, r):
    """The strike's response over 1.5 s from the impact: the COM's largest move back from where
    it stood [m], the impulse the bob gave [N s], the waist pitch's span [deg] and the largest
    sole tilt [deg]."""
    t, logs, t_imp = r.logs["t"], r.logs, _impact_time(s)
    window = (t > t_imp) & (t <= t_imp + 1.5)
    com = logs["com_B"][0]
    rest = np.mean(com[(t > t_imp - 0.2) & (t <= t_imp)])
    return {"com_back": rest - np.min(com[window]),
            "impulse": mt.bob_push_metrics(t, logs["bob_push"], r.fell)["strike_impulse_n_s"],
            "pitch_span": np.ptp(logs["pelvis_rpy"][1][window]) * DEG,
            "foot_tilt": np.max(logs["foot_tilt"][:, window]) * DEG}


def test_experiment_I_strike_is_converged_in_the_plant_time_step(impact_runs):
    """Halving the plant's time step (1 to 0.5 ms; the controller keeps its T = 1 ms) leaves the
    strike's response at 0.64 m/s as it was: the COM's move back, the impulse and the waist
    pitch's span within 2 %, the soles' largest tilt within 0.1 deg (logic variant)."""
    s, runs = impact_runs
    fine = _short("experiment_I_slow", _impact_time(s) + 1.5)
    fine.time_step_s = s.time_step_s / 2
    assert fine.controller.period_s == s.controller.period_s == 1e-3
    coarse = _strike_response(s, runs["logic"])
    half = _strike_response(fine, simulate(build_diagram(fine, estimator_mode="logic"),
                                           fine.duration_s, progress=False))
    assert coarse["com_back"] > 0.01 and coarse["foot_tilt"] > 0.5  # a real strike
    for key in ("com_back", "impulse", "pitch_span"):
        assert half[key] == pytest.approx(coarse[key], rel=0.02), (key, coarse, half)
    assert abs(half["foot_tilt"] - coarse["foot_tilt"]) < 0.1, (coarse, half)


def test_experiment_I_bob_leans_with_its_static_weight_component(impact_runs):
    """Once it has stopped, the bob leans on the torso with m g sin(phi) (its weight's component
    along its arc; within 10 %: the robot still sways at the end of the 4.2 s run)."""
    s, runs = impact_runs
    t, push = runs["logic"].logs["t"], runs["logic"].logs["bob_push"]
    end = t >= t[-1] - 0.2
    static = s.impact.mass_kg * 9.81 * np.sin(push[2][end])
    assert np.all(static > 0.0)  # the bob hangs on the robot's side of its vertical
    assert np.mean(-push[0][end]) == pytest.approx(np.mean(static), rel=0.10)


@pytest.fixture(scope="module")
def caught_impact_run():
    s = _short("experiment_I_slow", 4.2)
    s.impact.catch = True  # the bob is taken back 0.5 s after the strike
    return s, simulate(build_diagram(s, estimator_mode="logic"), s.duration_s, progress=False)


def test_experiment_I_robot_returns_to_its_posture_once_the_bob_is_taken_away(
        impact_runs, caught_impact_run):
    """Exp. I (0.64 m/s): with the bob left hanging against the torso (2.8 N at 0.8 m) the
    series-elastic robot settles with its waist pitched back (measured 0.74 deg at 6 s: the
    admittance yields and the joint springs deflect under the lean); with the bob taken back
    0.5 s after the strike nothing pushes any more and the robot returns to its pre-impact
    posture (its equilibrium is unique): within 0.3 deg."""
    s, runs = impact_runs
    hanging = mt.impact_metrics(runs["logic"].logs, _impact_time(s), runs["logic"].fell)
    s_c, caught = caught_impact_run
    assert s_c.impact.catch and not s.impact.catch
    freed = mt.impact_metrics(caught.logs, _impact_time(s_c), caught.fell)
    assert not caught.fell
    assert hanging["final_waist_pitch_offset_deg"] < -0.5
    assert abs(freed["final_waist_pitch_offset_deg"]) < 0.3


def test_experiment_I_rigid_admittance_yields_to_the_lean_as_its_virtual_spring(
        rigid_impact_runs):
    """Exp. I at 1.15 m/s on the rigid robot (eq. (13) is exact there): the bob, hanging on the
    torso after the strike, is a constant external torque F h about the ankles, and eq. (4)'s
    static answer is the virtual spring's deflection F h / K_d^y: theta_d^y moves back by that
    much from its pre-impact value (within 10 %), while the IK keeps the waist level."""
    s, runs = rigid_impact_runs
    logs = runs["logic"].logs
    t = logs["t"]
    before = (t >= _impact_time(s) - 0.2) & (t <= _impact_time(s))
    end = t >= t[-1] - 0.2
    lean_torque = np.mean(-logs["bob_push"][0][end]) * s.impact.target_height_m
    expected = lean_torque / s.controller.K_d[1]  # [rad], back (negative theta^y)
    theta = logs["theta_d"][1]
    assert np.mean(theta[end]) - np.mean(theta[before]) == pytest.approx(-expected, rel=0.10)


def _both_variants(s):
    """The scenario run once with the logic estimator and once with always_update."""
    return {mode: simulate(build_diagram(s, estimator_mode=mode), s.duration_s, progress=False)
            for mode in ("logic", "always_update")}


def _assert_the_papers_contrast(s, runs):
    """Exp. I's contrast: the logic variant recovers within 3 s of the strike with its estimate
    held near flat (< 0.5 deg); always_update's estimate follows the tilting feet (> 5 deg,
    within 20 %) and it falls."""
    logic = runs["logic"]
    m = mt.impact_metrics(logic.logs, _impact_time(s), logic.fell)
    assert not logic.fell
    assert m["recovery_time_s"] is not None and m["recovery_time_s"] <= 3.0
    assert np.max(np.abs(logic.logs["alpha_est"])) * DEG < 0.5
    other = runs["always_update"]
    tilt = np.max(other.logs["foot_tilt"]) * DEG
    est = np.max(np.abs(other.logs["alpha_est"][1])) * DEG
    assert other.fell and est > 5.0 and est == pytest.approx(tilt, rel=0.2)


@pytest.fixture(scope="module")
def rigid_impact_runs():
    # The scenario's 6 s (4.6 s after the strike). always_update's fall is chaotic: it came at
    # t = 4.29 s on the machine these tests were written on and at 4.79 s on a later one
    # (another CPU: numpy's and OpenBLAS's kernels differ in the last bits), so a window cut
    # just after one machine's fall time is not a test of "it falls".
    s = load_scenario("experiment_I_rigid")
    assert s.duration_s == 6.0
    return s, _both_variants(s)


def test_experiment_I_rigid_robot_shows_the_papers_contrast_at_the_papers_impact(
        rigid_impact_runs):
    """Exp. I at 1.15 m/s on the rigid robot: the logic variant recovers within 3 s with its
    estimate held near flat; always_update follows the tilting feet and falls."""
    s, runs = rigid_impact_runs
    assert s.robot_variant == "rigid" and s.impact.release_angle_deg == 25.0
    _assert_the_papers_contrast(s, runs)


def test_experiment_I_with_16x_stiffer_springs_shows_the_papers_contrast_at_the_papers_impact():
    """Exp. I at 1.15 m/s on the series-elastic robot with every spring 16x the data sheet's (a
    what-if, spring_scale; between the variants' limits there, 0.901 and 1.206 m/s in the
    impact_springs study): the logic variant recovers within 3 s with its estimate held near
    flat; always_update follows the tilting feet and falls (at t = 3.01 s)."""
    s = load_scenario("experiment_I")
    for group in ("legs", "waist", "arms"):
        set_scenario_value(s, f"spring_scale.{group}", 16.0)
    assert s.robot_variant == "series_elastic" and s.impact.release_angle_deg == 25.0
    s.duration_s = _impact_time(s) + 2.0
    _assert_the_papers_contrast(s, _both_variants(s))


@pytest.fixture(scope="module")
def hydroelastic_impact_runs():
    s = load_scenario("experiment_I")
    set_scenario_value(s, "contact", "hydroelastic")
    set_scenario_value(s, "impact_speed_m_s", 0.49)
    s.duration_s = 5.0  # always_update falls at t = 4.50 s; logic back at 4.2 s
    return s, _both_variants(s)


@pytest.mark.slow
def test_experiment_I_hydroelastic_pads_logic_survives_where_always_update_falls(
        hydroelastic_impact_runs):
    """Exp. I on the hydroelastic pads at 0.49 m/s (between the two variants' limits, 0.467
    and 0.523 m/s in the impact_threshold_hydroelastic study): the logic variant stands with
    its estimate held near flat; always_update follows the tilting feet and falls."""
    s, runs = hydroelastic_impact_runs
    assert s.contact == "hydroelastic"
    logic, other = runs["logic"], runs["always_update"]
    assert not logic.fell
    assert np.max(np.abs(logic.logs["alpha_est"])) * DEG < 0.5
    tilt = np.max(other.logs["foot_tilt"]) * DEG
    est = np.max(np.abs(other.logs["alpha_est"][1])) * DEG
    assert other.fell and est > 5.0 and est == pytest.approx(tilt, rel=0.2)


@pytest.mark.slow
def test_experiment_I_hydroelastic_pads_show_the_papers_contrast(hydroelastic_impact_runs):
    """Exp. I on the pads at 0.49 m/s, between the variants' limits: the full contrast, recovery
    within 3 s included (measured: logic back within 1 deg in 2.90 s, always_update falls at
    4.50 s).  Until the controller's initial COM reference was taken from its own model (it
    had been the sagged robot's, which jolted every run at its start) this was a strict xfail
    at 3.18 s."""
    s, runs = hydroelastic_impact_runs
    _assert_the_papers_contrast(s, runs)


@pytest.mark.slow
def test_experiment_I_hydroelastic_pads_show_the_papers_contrast_with_the_bob_taken_away():
    """Exp. I on the pads at 0.51 m/s with the bob taken back 0.5 s after the strike (between
    the variants' limits with the catch, always_update failing at 0.495 and logic surviving
    0.538 m/s in impact_threshold_caught): the full contrast, recovery within 3 s included
    (measured: logic back in 1.24 s, always_update falls at 3.96 s).

    Not 0.525 m/s, the speed this test had until 2026-12-21: there always_update is on a knife
    edge (it stands on its tilted feet, 31 deg, or falls at 4.03 s, by which OpenBLAS kernels
    numpy picks: SkylakeX or Haswell), and at 0.52 it stands under both.  At 0.50, 0.51 and
    0.53 it falls at the same time under both (docs/experiment_I.md)."""
    s = load_scenario("experiment_I")
    set_scenario_value(s, "contact", "hydroelastic")
    set_scenario_value(s, "impact_speed_m_s", 0.51)
    s.impact.catch = True
    s.duration_s = 5.0
    _assert_the_papers_contrast(s, _both_variants(s))


@pytest.mark.xfail(strict=True, reason=(
    "measured: at the paper's impact (1.15 m/s, experiment_I.yaml) the logic variant falls "
    "backward 1.0 s after the strike (t = 2.39 s), its feet tilting 35 deg while the estimate "
    "stays within 0.010 deg of flat (the gate closed 96 % of the time after the impact); it "
    "survives up to 0.703 m/s (impact_threshold), up to 0.706-0.777 m/s whatever the sagittal "
    "K_d (400-600) and B_d (120-240) (impact_gains), and up to 0.613-0.811 m/s wherever "
    "the bob strikes the torso shell's front (0.90-0.67 m; impact_strike); the rigid robot "
    "variant recovers at 1.15 m/s on point contact, and so does this robot with its springs "
    "8x (limit 1.152 m/s) or 16x (1.188 m/s) the data sheet's 395 N m/rad (impact_springs "
    "study)"))
def test_experiment_I_logic_recovers_at_the_papers_impact():
    """Exp. I at the paper's 1.15 m/s: with the logic the robot recovers within 3 s."""
    s = load_scenario("experiment_I")
    t_imp = _impact_time(s)
    s.duration_s = t_imp + 3.0
    r = simulate(build_diagram(s, estimator_mode="logic"), s.duration_s, progress=False)
    m = mt.impact_metrics(r.logs, t_imp, r.fell)
    assert not r.fell
    assert m["recovery_time_s"] is not None and m["recovery_time_s"] <= 3.0

def _impact_time(s):
    """Release time plus the swing from the release angle to the impact angle (energy ODE)."""
    im = s.impact
    phi, w, t, dt = math.radians(im.release_angle_deg), 0.0, 0.0, 1e-5
    while phi > math.radians(im.impact_angle_deg):
        w -= 9.81 / im.length_m * math.sin(phi) * dt
        phi += w * dt
        t += dt
    return im.release_time_s + t


@pytest.mark.parametrize("name", ["experiment_II", "experiment_III"])
def test_a_run_shorter_than_the_metrics_window_prints_its_table(tmp_path, capsys, name):
    # --duration is valid at any value > 0; a run that ends before the window the slope and
    # surfboard metrics are taken over has none of them: the table says so, no traceback.
    status = cli.main(["run", name, "--out", str(tmp_path), "--duration", "0.05"])
    out = capsys.readouterr().out
    assert status == 0
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert data["metrics_window_start_s"] > 0.05 and "waist_pitch_range_deg" not in data
    assert "the run ended before the window" in out
    assert "waist pitch range" in out and "real-time factor" in out


def test_an_impact_run_that_ends_before_the_strike_says_so(tmp_path, capsys):
    # The bob strikes at about 1.34 s; a 0.05 s run has no recovery to report (not "0 s").
    status = cli.main(["run", "experiment_I_slow", "--out", str(tmp_path), "--duration", "0.05",
                       "--quiet"])
    out = capsys.readouterr().out
    assert status == 0
    data = json.loads((tmp_path / "metrics.json").read_text())
    for mode in ("logic", "always_update"):
        v = data["variants"][mode]
        assert v["reached_impact"] is False
        assert v["recovery_time_s"] is None and v["strike_impulse_n_s"] is None
    assert out.count("run ended before the impact") == 2 and "recovers in" not in out


def test_a_run_with_scaled_springs_says_so_in_its_table(tmp_path, capsys):
    # A what-if robot's numbers must not pass for COMAN's: the table's first row names the
    # springs' multipliers, and metrics.json keeps them with the scenario.
    yaml = tmp_path / "stiff.yaml"
    yaml.write_text("name: stiff\nspring_scale: {legs: 8, waist: 8}\n"
                    "controller: {compliant: false, K_d: [225, 400], B_d: [135, 120]}\n")
    status = cli.main(["run", str(yaml), "--out", str(tmp_path / "out"), "--duration", "0.05",
                       "--quiet"])
    out = capsys.readouterr().out
    assert status == 0
    assert "robot springs (data sheet x)" in out and "legs x8, waist x8, arms x1" in out
    data = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert data["scenario"]["spring_scale"] == {"legs": 8.0, "waist": 8.0, "arms": 1.0}


def test_the_impact_figure_draws_the_runs_own_firm_region(tmp_path, monkeypatch):
    # Synthetic logs, no simulation: make_plots must hand Fig. 8 the scenario's cop_region.
    from slopebal_drake import plotting
    from slopebal_drake.experiments import FIGURES, make_plots

    drawn = {}

    def fig8(logs_by_mode, **kwargs):
        drawn.update(kwargs)
        return real(logs_by_mode, **kwargs)

    real = plotting.fig8_impact
    monkeypatch.setattr(plotting, "fig8_impact", fig8)
    s = load_scenario("experiment_I")
    s.controller.cop_region = [-0.02, 0.05, -0.09, 0.09]
    s.impact.direction = "back"  # the push is drawn toward +x
    n = 50
    log = {"t": np.linspace(0.0, 1.0, n), "gate": np.ones((1, n)), "p_cop": np.zeros((2, n)),
           "alpha_foot": np.zeros((2, n)), "alpha_est": np.zeros((2, n)),
           "board_angles": np.zeros((2, n))}
    paths = make_plots("impact", {"logic": log}, s, tmp_path, {"logic": {}})
    assert list(drawn["region"]) == [-0.02, 0.05, -0.09, 0.09]
    assert drawn["direction"] == "back"
    assert paths == [tmp_path / FIGURES["fig8"]] and paths[0].is_file()


def _errored(mode: str, t_stop: float):
    from slopebal_drake.run import RunResult

    logs = {"t": np.linspace(0.0, t_stop, 5)}
    return RunResult(logs=logs, fell=False, fall_time_s=None, sim_time_s=t_stop,
                     wall_time_s=1.0, error="SAP: The Hessian of the momentum cost is NaN")


def test_a_slope_run_stopped_by_the_solver_does_not_read_as_standing():
    # ``fell`` is judged on the logs before the error: the table must say the run stopped.
    from slopebal_drake.experiments import comparison_rows, summarise

    s = load_scenario("experiment_II")
    data = summarise("slope", {"logic": {}}, s, {"logic": _errored("logic", 1.234)})
    rows = {q: run for q, run, _paper in comparison_rows(data)}
    assert rows["fell"] == "False (stopped by a solver error at t = 1.23 s)"
    assert rows["solver error"] == "SAP: The Hessian of the momentum cost is NaN"


def test_an_impact_variant_stopped_by_the_solver_is_not_reported_as_standing():
    from slopebal_drake.experiments import comparison_rows, summarise
    from slopebal_drake.run import RunResult

    s = load_scenario("experiment_I")
    ok = RunResult(logs={"t": np.zeros(1)}, fell=False, fall_time_s=None, sim_time_s=6.0,
                   wall_time_s=1.0)
    per_mode = {"logic": {"fell": False, "recovery_time_s": 1.5},
                "always_update": {"fell": False, "recovery_time_s": None}}
    data = summarise("impact", per_mode, s,
                     {"logic": ok, "always_update": _errored("always_update", 2.5)})
    rows = {q: run for q, run, _paper in comparison_rows(data)}
    assert rows["logic: outcome"] == "recovers in 1.50 s"
    assert rows["always_update: outcome"] == "stopped by a solver error at t = 2.50 s"
    assert rows["always_update: solver error"].startswith("SAP:")


def test_a_slope_run_reports_its_foot_slip_and_a_friction_other_than_the_data_sheets():
    from slopebal_drake.experiments import comparison_rows, summarise
    from slopebal_drake.run import RunResult

    ok = RunResult(logs={"t": np.zeros(1)}, fell=False, fall_time_s=None, sim_time_s=15.0,
                   wall_time_s=1.0)
    s = load_scenario("experiment_II")
    s.board.friction = 0.3
    data = summarise("slope", {"logic": {"max_foot_slip_m": 0.0123}}, s, {"logic": ok})
    rows = {q: run for q, run, _paper in comparison_rows(data)}
    assert rows["foot slip on the board (max)"] == "12.30 mm"
    assert rows["sole-board friction"] == "0.3"
    s.board.friction = 1.0
    data = summarise("slope", {"logic": {"max_foot_slip_m": 0.0123}}, s, {"logic": ok})
    assert "sole-board friction" not in {q for q, _, _ in comparison_rows(data)}

"""The whole simulated robot linearised (slopebal_drake.analysis.full_robot), checked against the
nonlinear simulation of the same diagram.

One settled equilibrium of ``flat_balance`` (the experiments' controller: eq. 13, K_d = (225,
400), B_d = (135, 120)) is linearised once per module, closed and opened at the admittance's
torque input.  Known failures are strict xfails with the measured numbers in their reasons.
"""

import dataclasses
import math
import warnings

import numpy as np
import pytest

from slopebal_drake.analysis import full_robot as fr
from slopebal_drake.analysis import margins as mg
from slopebal_drake.robot import model as robot_model
from slopebal_drake.scenario import ScenarioError, load_scenario


@pytest.fixture(scope="module")
def lin():
    return fr.linearize_setting(fr.FullRobotSetup())


@pytest.fixture(scope="module")
def margins(lin):
    red = lin.open.reduced()
    rho = lin.closed.max_abs_eig()
    return {axis: fr.loop_margins(fr.axis_loop_transfer(red, axis), max_abs_eig=rho)
            for axis in fr.AXES}


# ---- the linearisation itself --------------------------------------------------------------


def test_linear_model_predicts_the_nonlinear_map(lin):
    """A^k dz against F^k(z0 + dz) - F^k(z0) for a random dz (every state, 1e-6 rad / m / rad/s,
    1e-4 N m), 20 periods: the Simulator's event order (unrestricted plant step before the
    controller's discrete updates) and the blocks' one-period delays are in the map."""
    check = fr.prediction_check(lin.closed, steps=20, scale=1e-6)
    assert check["one_step"] < 1e-4, check
    assert check["max"] < 1e-3, check


def test_a_perturbation_that_opens_a_contact_is_named_in_the_refusal(lin):
    """The sole corners rest a few tens of um deep (point contact): a perturbation at the
    largest allowed step keeps all eight in contact, while one three times larger lifts some
    off the board, the map jumps, and the refusal's message says so and what to change."""
    at_max = fr.prediction_check(lin.closed, steps=1, scale=fr.MAX_FD_STEP)
    assert at_max["contacts"]["perturbed"] == at_max["contacts"]["equilibrium"] == 8
    assert at_max["one_step"] < lin.setup.max_one_step_error
    beyond = fr.prediction_check(lin.closed, steps=1, scale=3 * fr.MAX_FD_STEP)
    c = beyond["contacts"]
    assert c["perturbed"] < c["equilibrium"] == 8
    assert 0.0 < c["min_depth_m"] < 1e-4
    assert beyond["one_step"] > lin.setup.max_one_step_error
    message = fr.one_step_refusal(beyond, lin.setup, "point")
    assert "\n" not in message
    assert f"{c['perturbed']} contact points, the equilibrium's 8" in message
    assert f"allowed {fr.MIN_FD_STEP:g} to {fr.MAX_FD_STEP:g}" in message
    assert beyond["worst"]["state"] in message


@pytest.fixture(scope="module")
def slow_modes(lin):
    return fr.slow_mode_check(lin.closed)


def _slowest_rates(A, neutral, count):
    """ln|z| / T of the ``count`` largest-|z| eigenvalues of ``A`` that are not neutral, one
    per complex pair, largest first."""
    w = np.linalg.eigvals(A)
    w = [z for z in w[np.argsort(-np.abs(w))]
         if z.imag >= 0 and np.abs(neutral - z).min() > 1e-12]
    return np.log(np.abs(w[:count])) / 1e-3


def test_slowest_modes_decay_in_the_nonlinear_map_as_the_linear_model_says(lin, slow_modes):
    """The five slowest modes' decay rates (the largest |z| decides stability), the linear
    model's ln|z|/T against the nonlinear map's, iterated for 1 s from a 1e-4 perturbation
    along each mode: within 1e-3 1/s (measured within 1e-4: -0.0035, -0.0204, -0.157,
    -0.791, -0.933 1/s)."""
    expected = _slowest_rates(lin.closed.A, lin.closed.neutral_eigenvalues(), 5)
    simulated = np.array([r["simulated_rate_per_s"] for r in slow_modes])
    np.testing.assert_allclose(simulated, expected, atol=1e-3)
    assert all(r["agrees"] for r in slow_modes)
    assert expected[0] == pytest.approx(np.log(lin.closed.max_abs_eig()) / 1e-3)


def test_a_linear_model_with_a_spurious_unstable_mode_is_caught(lin):
    """The same map with a falsified model: the slowest mode's eigenvalue moved to 1.0001
    (growing at +0.1 1/s; eigenvectors unchanged, by a rank-one update v u^T).  The map
    still decays along it, so the check flags that mode alone, and the warning names it."""
    import scipy.linalg

    A = lin.closed.A
    w, vl, vr = scipy.linalg.eig(A, left=True, right=True)
    neutral = lin.closed.neutral_eigenvalues()
    k = next(i for i in np.argsort(-np.abs(w)) if np.abs(neutral - w[i]).min() > 1e-12)
    assert abs(w[k].imag) < 1e-12  # the slowest mode is real (-0.0035 1/s)
    v, u = vr[:, k].real, vl[:, k].real
    A_false = A + (1.0001 - w[k].real) * np.outer(v, u) / (u @ v)
    false_model = dataclasses.replace(lin.closed, A=A_false)
    check = fr.slow_mode_check(false_model, modes=2)
    assert check[0]["linear_rate_per_s"] == pytest.approx(np.log(1.0001) / 1e-3, rel=1e-6)
    assert check[0]["simulated_rate_per_s"] < 0.0 and not check[0]["agrees"]
    assert check[1]["agrees"]
    with pytest.warns(fr.LinearizationWarning, match=r"1 of the 2 slowest modes .*disagree"):
        fr.warn_if_slow_modes_disagree(check, 1e-6)


def test_open_and_closed_diagrams_agree_and_samples_are_not_state(lin):
    # closing the opened diagram's tau loop gives the closed diagram's Jacobian
    assert lin.closure_mismatch < 1e-5
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fr.warn_if_loops_disagree(lin.closure_mismatch)
    # the plant's sampled ports do not enter the next state (overwritten before read)
    assert fr.sampled_state_independence(lin.closed) == 0.0


def test_an_opened_loop_that_is_not_the_closed_one_is_caught(lin):
    """An opened model whose admittance does not read the cut tau (its B columns zero, as if a
    swapped block took the F/T feedback through another port, left connected) closes to
    A_open alone: it misses the F/T feedback B_tau C_tau, and the closure check warns."""
    opened, closed = lin.open, lin.closed
    it = [opened.input_index("tau_x"), opened.input_index("tau_y")]
    yt = [opened.output_index("tau_x"), opened.output_index("tau_y")]
    B = opened.B.copy()
    B[:, it] = 0.0
    cut = dataclasses.replace(opened, B=B)
    feedback = opened.B[:, it] @ opened.C[yt]
    expected = np.abs(closed.A - opened.A).max() / np.abs(closed.A).max()
    mismatch = fr.closure_mismatch(closed, cut)
    assert mismatch == pytest.approx(expected, rel=1e-12)
    assert mismatch == pytest.approx(np.abs(feedback).max() / np.abs(closed.A).max(), rel=0.01)
    assert mismatch > 100 * fr.CLOSURE_TOLERANCE
    with pytest.warns(fr.LinearizationWarning, match=r"opened at the admittance's tau"):
        fr.warn_if_loops_disagree(mismatch)


def test_ik_converged_far_below_the_perturbation(lin):
    """The IK's residual (COM, feet) over every evaluation vs the finite-difference step."""
    for model in (lin.closed, lin.open):
        assert model.ik_residual < 1e-3 * model.h, (model.ik_residual, model.h)


@pytest.mark.slow
def test_linearisation_refused_where_the_map_is_not_smooth(tmp_path):
    """On the hydroelastic pads the one-period map is not smooth at the finite differences'
    scale (measured one-step prediction error 0.10, against 5.5e-6 on point contact): the
    linearisation is refused with a message naming the cause, not returned."""
    from slopebal_drake.scenario import SCENARIO_DIR

    path = tmp_path / "flat_balance_hydroelastic.yaml"
    path.write_text((SCENARIO_DIR / "flat_balance.yaml").read_text() + "\ncontact: hydroelastic\n")
    with pytest.raises(fr.LinearizationError, match="hydroelastic contact is not smooth"):
        fr.linearize_setting(fr.FullRobotSetup(scenario=str(path)), open_loop=False)


def test_neutral_modes_are_the_robots_position_on_the_board(lin):
    neutral = lin.closed.neutral_eigenvalues()
    assert neutral.size == 3
    assert np.abs(neutral - 1.0).max() < 1e-7
    red = lin.closed.reduced()
    assert red.invariance_residual < 1e-10
    assert abs(red.max_abs_eig() - lin.closed.max_abs_eig()) < 1e-9


@pytest.mark.slow
def test_margins_do_not_depend_on_the_finite_difference_step(lin, margins):
    """The model at a 10x larger step (1e-5) has the same spectrum and margins: the default
    step is far enough above the contact solve's tolerance and below the map's nonlinearity
    (measured: the same to 3-4 digits at 1e-7, 1e-6 and 1e-5)."""
    other = fr.linearize_setting(fr.FullRobotSetup(h=1e-5))
    assert abs(other.closed.max_abs_eig() - lin.closed.max_abs_eig()) < 1e-8
    red = other.open.reduced()
    for axis, fm in margins.items():
        m, m2 = fm.margins, fr.loop_margins(fr.axis_loop_transfer(red, axis),
                                            max_abs_eig=other.closed.max_abs_eig()).margins
        for name in ("gain_margin_db", "delay_margin_ms", "disk_gain_margin_db",
                     "disk_phase_margin_deg"):
            assert getattr(m2, name) == pytest.approx(getattr(m, name), rel=1e-3), (axis, name)
        assert m2.phase_margin_deg == pytest.approx(m.phase_margin_deg, abs=0.1), axis


@pytest.mark.parametrize("h", [1e-7, 1e-4, float("nan")])
def test_a_finite_difference_step_outside_the_measured_range_is_refused(h):
    with pytest.raises(ValueError, match=r"FullRobotSetup.h = .* must be in \[1e-06, 1e-05\]"):
        fr.FullRobotSetup(h=h)


@pytest.mark.parametrize("field, value", [("settle_damped_s", -math.inf),
                                          ("settle_s", float("nan")), ("settle_s", -1.0)])
def test_a_settling_time_that_is_not_a_time_is_refused(field, value):
    with pytest.raises(ValueError, match=rf"FullRobotSetup.{field} = .* must be a time >= 0 s"):
        fr.FullRobotSetup(**{field: value})


@pytest.mark.slow
def test_without_the_iks_velocity_reference_the_delay_margins_grow(margins):
    """``controller.ik_velocity: zero`` (the joints get position references only): the loop
    loses the backward difference of q_d, a high-pass on its way to the joints' dampers, and
    both delay margins grow (measured: lateral 22.5 -> 29.7 ms, sagittal 47.2 -> 236.6 ms),
    the gain margins too or nearly (7.46 dB lateral against 5.55; 8.13 sagittal, the static
    one, unchanged)."""
    lin0 = fr.linearize_setting(fr.FullRobotSetup(settings=(("controller.ik_velocity",
                                                             "zero"),)))
    rho = lin0.closed.max_abs_eig()
    assert rho < 1.0
    red = lin0.open.reduced()
    for axis in fr.AXES:
        m0 = fr.loop_margins(fr.axis_loop_transfer(red, axis), max_abs_eig=rho).margins
        m = margins[axis].margins
        assert m0.delay_margin_ms > 1.2 * m.delay_margin_ms, axis
        assert m0.gain_margin_db > m.gain_margin_db - 0.1, axis


def test_the_analysis_refuses_an_ik_tolerance_it_would_override():
    from slopebal_drake.scenario import ScenarioError

    setup = fr.FullRobotSetup(settings=(("controller.ik_newton_tol", 1e-8),))
    with pytest.raises(ScenarioError, match=r"controller.ik_newton_tol: the analysis solves"):
        fr.analysis_scenario(setup)


def test_a_ramped_slope_of_zero_settles_as_the_level_board_does():
    """A ramp to 0 deg never moves the board (``board_still_from`` is -inf): the damped
    settling is the setup's default, not -inf (which ended in an OverflowError).  A ramp to
    10 deg at 4 deg/s from 1 s settles until it stops, plus the 1 s margin: its two smoothed
    corners take 1.4 s each (``board.ramp_in_s``) and cover 1.4 s of the 2.5 s at full rate
    between them, so it cruises 1.1 s and stops at 1 + 2 x 1.4 + 1.1 = 4.9 s."""
    assert fr.ramped_slope_setup(0.0).settle_damped_s == fr.FullRobotSetup().settle_damped_s
    assert fr.ramped_slope_setup(10.0).settle_damped_s == pytest.approx(4.9 + 1.0)


def test_gain_swap_reproduces_the_finite_differences(lin):
    swap = fr.GainSwap(lin.closed)
    assert swap.reconstruction_error() < 1e-9
    assert abs(swap.max_abs_eig() - lin.closed.max_abs_eig()) < 1e-12


# ---- stability and margins at the experiments' gains ----------------------------------------


def test_default_gains_stable_with_positive_margins(lin, margins):
    rho = lin.closed.max_abs_eig()
    assert rho < 1.0
    for axis, fm in margins.items():
        m = fm.margins
        # the loop broken at tau and closed again has the closed diagram's spectrum
        L = fr.axis_loop_transfer(lin.open.reduced(), axis)
        assert abs(mg.max_abs_eig(L) - rho) < 1e-6, axis
        assert m.stable, axis
        assert m.gain_margin_db > 0.0, (axis, m)
        assert m.delay_margin_ms > 0.0, (axis, m)
        assert fm.phase_margin_lag_deg > 0.0, (axis, fm)



def test_full_gain_margin_is_the_destabilising_gain(lin, margins, destabilising_gain):
    """The reported gain margin per axis is the loop-gain factor at which the closed loop's
    eigenvalues leave the unit circle (scaling the F/T torque the admittance reads), found
    from the eigenvalues alone; with gravity the static gain is negative, so it can be the
    crossing at w = 0 that the sampled response cannot show."""
    red = lin.open.reduced()
    for axis, fm in margins.items():
        L = fr.axis_loop_transfer(red, axis)
        k = destabilising_gain(L)
        assert fm.margins.gain_margin_db == pytest.approx(20 * math.log10(k), abs=0.01), (
            axis, fm.margins, k)


@pytest.mark.xfail(strict=True, reason=(
    "python-control's phase margin (arg L + 180 wrapped to [-180, 180)) is negative at the "
    "experiments' gains although the loop is stable: measured -75.5 deg lateral (crossover "
    "10.1 rad/s, arg L = +104 deg) and -41.0 deg sagittal (3.91 rad/s, arg L = +139 deg): "
    "-1 lies that far in the lead direction; the smallest destabilising lag over all "
    "crossovers is 138.0 deg and 120.8 deg, delay margins 22.5 ms and 47.2 ms, gain margins "
    "5.5 dB and 8.1 dB (sagittal: the static crossing); "
    "python-control's disk margins are positive (33.6 deg / 5.4 dB and 38.8 deg / 6.4 dB)"))
def test_python_control_phase_margin_positive(margins):
    for axis, fm in margins.items():
        assert fm.margins.phase_margin_deg > 0.0, (axis, fm.margins.phase_margin_deg)


def test_disk_margins_positive_and_inside_the_classical_ones(margins):
    """python-control's disk margins exist (the loop is stable) and bound the classical ones:
    a gain-only change up to the disk gain margin and a phase rotation (lead or lag) up to the
    disk phase margin are both inside the disk, so neither may reach -1, i.e. the disk gain
    margin <= the gain margin and the disk phase margin <= |pm_k| at every gain crossover."""
    for axis, fm in margins.items():
        m = fm.margins
        assert m.disk_margin > 0.0, axis
        assert 0.0 < m.disk_gain_margin_db <= m.gain_margin_db, (axis, m)
        smallest_rotation = min(abs(pm) for pm in fm.crossover_phase_margins_deg)
        assert 0.0 < m.disk_phase_margin_deg <= smallest_rotation, (axis, m, smallest_rotation)


def test_nyquist_count_agrees_with_the_eigenvalues(lin, margins):
    """Stability by two methods: python-control's Nyquist encirclements N plus the open
    loop's unstable poles P equals the number of closed-loop eigenvalues outside the unit
    circle, at the experiments' gains (0) and with an added F/T delay 5 periods beyond the delay
    margin (unstable)."""
    red = lin.open.reduced()
    for axis, fm in margins.items():
        assert fm.nyquist_unstable_poles == 0, (axis, fm)
        L = mg.with_delay(fr.axis_loop_transfer(red, axis),
                          math.ceil(fm.margins.delay_margin_ms) + 5)
        delayed = fr.loop_margins(L)
        outside = int(np.sum(np.abs(mg.closed_loop_eigenvalues(L)) > 1.0))
        assert outside > 0, axis
        assert delayed.nyquist_unstable_poles == outside, (axis, delayed, outside)


def test_delay_margin_agrees_with_the_delay_map(lin, margins):
    """The smallest added F/T delay (whole periods) that destabilises the loop follows the
    delay margin of the loop transfer: ceil(delay margin / T)."""
    swap = fr.GainSwap(lin.closed)
    for axis, fm in margins.items():
        d = fr.first_unstable_delay(swap, axis)
        assert d == math.ceil(fm.margins.delay_margin_ms), (axis, d, fm.margins.delay_margin_ms)


def test_margins_code_on_the_reduced_model_equals_compute_margins():
    """loop_margins (python-control on the sampled frequency response) gives
    compute_margins' numbers (python-control on the transfer function) on a small loop."""
    from slopebal_drake.analysis.reduced_model import ReducedModelParams

    p = ReducedModelParams()
    p = p.replace(B_d=0.6 * math.sqrt(p.K_d * p.I))
    L = mg.reduced_loop_transfer(p, method="closed_form")
    a, b = mg.compute_margins(L), fr.loop_margins(L).margins
    assert b.gain_margin_db == pytest.approx(a.gain_margin_db, rel=1e-6)
    assert b.phase_margin_deg == pytest.approx(a.phase_margin_deg, rel=1e-6)
    assert b.delay_margin_ms == pytest.approx(a.delay_margin_ms, rel=1e-6)


# ---- a destabilising setting: analysis and simulation on the same side ----------------------


def test_paper_gains_unstable_and_the_simulation_diverges(lin):
    """eq. (12), K_d = (225, 110), B_d = (135, 50), identified K_s: max|z| > 1 from the gain
    swap and from a fresh linearisation of a diagram built with them, and the nonlinear
    simulation from the same state, nudged, diverges; the default setting's, nudged the same
    way, does not."""
    check = fr.destabilising_check(lin, sim_s=0.5)
    assert check["max_abs_eig"] > 1.0
    assert check["max_abs_eig_gain_swap"] == pytest.approx(check["max_abs_eig"], rel=1e-6)
    assert check["simulation_diverged"], check
    calm = fr.simulate_from_equilibrium(
        lin.closed.map.loop, lin.equilibrium, 0.5,
        push=fr.nudge_push(lin.equilibrium, fr.DESTABILISING_NUDGE))
    assert not calm["diverged"]
    tau = calm["logs"]["tau"][:, 1:]
    assert np.ptp(tau, axis=1).max() < 1.0  # N m: stays at rest


# ---- predictions against simulation ---------------------------------------------------------


PUSH_TOL = 0.25


def test_robot_inertia_about_base_sums_the_bodies_about_the_feet_midpoint():
    """eq. (4)'s I: each body's inertia about its COM moved to B's origin (parallel axes,
    ``I_c + m (|r|^2 1 - r r^T)``) and summed, in a B made here from the feet (origin midway
    between the sole points 0.025 m below the F/T frames, axes the flat feet's), the robot at
    its nominal posture placed anywhere."""
    from pydrake.math import RigidTransform, RollPitchYaw

    plant, robot = robot_model.make_controller_plant()
    ctx = plant.CreateDefaultContext()
    robot_model.set_joint_posture(plant, ctx, robot, robot_model.nominal_posture_vector())
    rng = np.random.default_rng(7)
    X_WP = RigidTransform(RollPitchYaw(rng.uniform(-0.3, 0.3, 3)), rng.uniform(-1, 1, 3))
    plant.SetFreeBodyPose(ctx, plant.GetBodyByName("pelvis", robot), X_WP)
    X_WL, X_WR = (plant.GetFrameByName(n, robot).CalcPoseInWorld(ctx) for n in ("l_foot", "r_foot"))
    p_WBo = 0.5 * (X_WL.multiply([0.0, 0.0, -0.025]) + X_WR.multiply([0.0, 0.0, -0.025]))
    R_BW = X_WL.rotation().matrix().T
    I_B = np.zeros((3, 3))
    for index in plant.GetBodyIndices(robot):
        body = plant.get_body(index)
        M = body.CalcSpatialInertiaInBodyFrame(ctx)
        mass, c = M.get_mass(), M.get_com()
        I_Bo = M.CalcRotationalInertia().CopyToFullMatrix3()  # about the body origin, body frame
        I_com = I_Bo - mass * (c @ c * np.eye(3) - np.outer(c, c))
        X = body.EvalPoseInWorld(ctx)
        R = R_BW @ X.rotation().matrix()
        r = R_BW @ (X.multiply(c) - p_WBo)
        I_B += R @ I_com @ R.T + mass * (r @ r * np.eye(3) - np.outer(r, r))
    got = fr.robot_inertia_about_base(plant, ctx, robot)
    np.testing.assert_allclose(got, [I_B[0, 0], I_B[1, 1]], rtol=1e-10)


@pytest.fixture(scope="module")
def pushes(lin):
    return {axis: fr.push_response(lin, axis) for axis in fr.AXES}


def test_push_linear_model_matches_simulation(pushes):
    for axis, r in pushes.items():
        assert not r["diverged"]
        e = r["errors"]["linear_model"]
        assert e["omega_error"] < 0.05 and e["zeta_error"] < 0.05, (axis, e)
        assert e["peak_error"] < 0.05, (axis, e)  # measured 1e-5 lateral, 0.022 sagittal


def test_push_lateral_matches_the_virtual_spring_damper(pushes):
    """eq. (4) with K_d, B_d and the robot's inertia about B's x axis, within 25 %."""
    _assert_push_has_eq4_dynamics("lateral", pushes["lateral"])


@pytest.mark.xfail(strict=True, reason=(
    "sagittal push vs eq. (4) (K_d 400, B_d 120, robot inertia about B_y 10.7 kg m^2: "
    "w_n 6.12 rad/s, zeta 0.92): the simulation gives w_n 4.01 rad/s, zeta 0.385 (errors 34 % "
    "and 58 %); the compliant robot with the stiff formula (13) is softer and far less damped "
    "than the virtual system; the compliant pendulum of Fig. 3 with the identified K_s = 668 "
    "predicts 4.70 rad/s, 0.43 (test_push_matches_the_compliant_pendulum); on the rigid "
    "variant, where (13) is exact, eq. (4) holds within 6 % (test_push_rigid_robot_...), "
    "and so it does with every spring 16x the data sheet's (6.4 % and 5.6 %; "
    "test_push_with_16x_...)"))
def test_push_sagittal_matches_the_virtual_spring_damper(pushes):
    _assert_push_has_eq4_dynamics("sagittal", pushes["sagittal"])


def _compliant_pendulum_pair(K_d, B_d, I, K_s, mgl):
    """(w_n, zeta) of the slowest pair of Fig. 3's pendulum with the spring K_s between
    theta_d and the COM, closed by eq. (13): from I q'' = mgl q + K_s (theta_d - q) and
    B_d theta_d' + K_d theta_d = -K_s (theta_d - q) - mgl theta_d, the characteristic
    polynomial (I s^2 + K_s - mgl)(B_d s + K_s + mgl + K_d) - K_s^2."""
    poly = np.polymul([I, 0.0, K_s - mgl], [B_d, K_s + mgl + K_d])
    poly[-1] -= K_s**2
    roots = np.roots(poly)
    pair = roots[np.abs(roots.imag) > 1e-9]
    if pair.size:
        return abs(pair[0]), -pair[0].real / abs(pair[0])
    slow = np.sort(roots.real)[-2:]  # overdamped: the two slowest real poles
    w = math.sqrt(slow[0] * slow[1])
    return w, -(slow[0] + slow[1]) / (2.0 * w)


def test_push_matches_the_compliant_pendulum(lin, pushes):
    """Fig. 3's pendulum with the identified K_s, closed by eq. (13), within 25 % (both axes)."""
    p = lin.closed.map.loop.controller.admittance.params
    for axis, r in pushes.items():
        assert not r["compliant"]  # eq. (13): the experiments' formula
        a = fr.AXES.index(axis)
        I = r["predicted"]["plant_inertia"]["I"]
        omega_n, zeta = _compliant_pendulum_pair(r["K_d"], r["B_d"], I, p.K_s[a],
                                                 p.m * p.g * p.l)
        sim = r["simulation"]
        assert abs(sim["omega_n"] / omega_n - 1.0) < PUSH_TOL, (axis, sim, omega_n)
        assert abs(sim["zeta"] / zeta - 1.0) < PUSH_TOL, (axis, sim, zeta)



def _assert_push_has_eq4_dynamics(axis, r):
    """A push response (``fr.push_response``) that did not diverge and whose COM angle has the
    natural frequency and damping ratio of eq. (4), I q'' + B_d q' + K_d q = 0, with K_d, B_d
    and the robot's inertia about B's axis, within PUSH_TOL."""
    assert not r["diverged"]
    I = r["predicted"]["plant_inertia"]["I"]  # the robot's inertia about B's axis
    assert 8.0 < I < 13.0, (axis, I)  # kg m^2: m l^2 + I_c of a 31.5 kg, 0.53 m robot
    omega_n = math.sqrt(r["K_d"] / I)
    zeta = r["B_d"] / (2.0 * math.sqrt(r["K_d"] * I))
    sim = r["simulation"]
    assert abs(sim["omega_n"] / omega_n - 1.0) < PUSH_TOL, (axis, sim, omega_n)
    assert abs(sim["zeta"] / zeta - 1.0) < PUSH_TOL, (axis, sim, zeta)


@pytest.fixture(scope="module")
def rigid_lin():
    return fr.linearize_setting(fr.FullRobotSetup(scenario="flat_balance_rigid"))


@pytest.fixture(scope="module")
def rigid_pushes(rigid_lin):
    assert rigid_lin.closed.max_abs_eig() < 1.0
    return {axis: fr.push_response(rigid_lin, axis) for axis in fr.AXES}


def test_neutral_modes_found_when_the_yaw_couples_into_the_torque_memory(rigid_lin):
    """On the rigid variant with drake 1.58 the yaw column's entry in the admittance's tau_x
    memory came out -7.6 N m/rad (the contact solve's kink at ~5e-6 rad, see split_neutral)
    instead of -0.10 with drake 1.51: the yaw mode's eigenvector is then mostly that torque,
    and the three neutral modes must still be found at 1, the rest of the spectrum unchanged."""
    model = rigid_lin.closed
    A = model.A.copy()
    A[model.index("controller/admittance[2]"), model.index("pelvis_rz_W")] = -7.6
    rest, neutral = fr.split_neutral(A, model.state_names)
    assert neutral.size == 3 and np.abs(neutral - 1.0).max() < 1e-7, neutral
    # Their eigenvectors lean on the torque memory: in raw units one neutral mode's weight on
    # the neutral coordinates is below split_neutral's 0.2 threshold (a check that this test
    # exercises the case it is about).  The three eigenvalues agree to about 1e-10, so which
    # of them is the yaw mode's, and how eig splits their eigenspace, moves with the last
    # digits of the Jacobian (0.13 / 0.13 / 1.0 and 0.17 / 0.22 / 1.0 for two equilibria 1e-18
    # apart in the controller's initial COM): take the smallest weight.
    ev, V = np.linalg.eig(A)
    idx = [model.index(n) for n in fr.NEUTRAL_COORDINATES]
    weights = []
    for e in neutral:
        k = int(np.argmin(np.abs(ev - e)))
        weights.append(np.abs(V[idx, k]).max() / np.abs(V[:, k]).max())
    assert min(weights) < 0.2, weights
    assert abs(np.abs(rest).max() - model.max_abs_eig()) < 1e-9


def test_push_rigid_robot_matches_the_virtual_spring_damper(rigid_pushes):
    """eq. (5) on the full robot it was derived for: on the rigid variant, where the stiff
    formula (13) is exact, a pelvis push's COM angle has eq. (4)'s natural frequency and damping
    ratio (K_d, B_d, the robot's inertia about B's axis) within 25 %, both axes."""
    for axis, r in rigid_pushes.items():
        _assert_push_has_eq4_dynamics(axis, r)


def test_push_rigid_linear_model_matches_simulation(rigid_pushes):
    """The rigid variant's linear model predicts the simulated push: natural frequency,
    damping ratio and peak COM angle within 10 % (measured: lateral 1.8 / 1.9 / 1.6 %, sagittal
    6.8 / 1.4 / 4.3 %).  With a 1e-4 N finite-difference push the contact solve returned the
    same iterate and the lateral push column was all zero (a flat linear response)."""
    for axis, r in rigid_pushes.items():
        assert not r["diverged"]
        e = r["errors"]["linear_model"]
        assert max(e["omega_error"], e["zeta_error"], e["peak_error"]) < 0.10, (axis, e)


def test_push_with_16x_stiffer_springs_matches_the_virtual_spring_damper(tmp_path):
    """The sagittal xfail above is the springs': with every series-elastic spring 16x the data
    sheet's (flat_balance with spring_scale, a what-if), a pelvis push's COM angle has eq. (4)'s
    natural frequency and damping ratio (K_d, B_d, the robot's inertia about B's axis) within
    25 %, both axes, as on the rigid variant."""
    from slopebal_drake.scenario import SCENARIO_DIR

    text = (SCENARIO_DIR / "flat_balance.yaml").read_text()
    path = tmp_path / "flat_balance_springs_x16.yaml"
    path.write_text(text + "\nspring_scale: {legs: 16, waist: 16, arms: 16}\n")
    lin = fr.linearize_setting(fr.FullRobotSetup(scenario=str(path)))
    assert lin.closed.max_abs_eig() < 1.0
    for axis in fr.AXES:
        _assert_push_has_eq4_dynamics(axis, fr.push_response(lin, axis))


TILT_FREQS = (0.2, 0.5, 1.0, 2.0)
TILT_WINDOWS = {"min_window_s": 0.5, "periods": 1, "settle_s": 0.5, "ramp_s": 0.5}


def _tilt_errors(rows):
    return [(r["f_hz"], name, round(r[name]["gain_error"], 3),
             round(r[name]["phase_error_deg"], 1))
            for r in rows for name in ("waist_pitch", "x_cop")]


def _tilt_ok(rows):
    return all(r[name]["gain_error"] < 0.2 and abs(r[name]["phase_error_deg"]) < 20.0
               for r in rows for name in ("waist_pitch", "x_cop"))


@pytest.mark.slow
def test_board_tilt_small_amplitude_matches_linear_model(lin):
    """0.2 deg board pitch at 0.2, 0.5, 1, 2 Hz: waist pitch and x_cop within 20 %, 20 deg."""
    rows = fr.board_tilt_response(lin, TILT_FREQS, amplitude_deg=0.2, **TILT_WINDOWS)
    assert not any(r["diverged"] for r in rows)
    assert _tilt_ok(rows), _tilt_errors(rows)


# The issue's 2 deg tilts, 0.2-2 Hz: four frequencies below 1 Hz, three from 1 to 2 Hz.
TILT_2DEG_FREQS = (0.2, 0.3, 0.45, 0.6, 1.0, 1.5, 2.0)
X_COP_MINUS = -0.03  # the firm region's rear bound of eq. (21) [m] (the paper's value)
COP_MARGIN_M = 5e-4  # frequencies whose predicted COP comes within this of the bound: unsorted


@pytest.fixture(scope="module")
def tilts_2deg(lin):
    """2 deg board pitch at TILT_2DEG_FREQS, each row with the linear model's predicted lowest
    x_cop: the equilibrium COP minus amplitude times the linear |x_cop / board pitch| gain."""
    rows = fr.board_tilt_response(lin, TILT_2DEG_FREQS, amplitude_deg=2.0, **TILT_WINDOWS)
    x_eq = lin.equilibrium.p_cop[0]
    for r in rows:
        r["x_cop_lin_min"] = x_eq - math.radians(2.0) * r["x_cop"]["gain_lin"]
    return rows


def _firm(r):
    return r["x_cop_lin_min"] > X_COP_MINUS + COP_MARGIN_M


def _outside(r):
    return r["x_cop_lin_min"] < X_COP_MINUS - COP_MARGIN_M


@pytest.mark.parametrize("dc_gain", [-1.02, -1.05, -1.1, -0.9, -0.5])
def test_the_nyquist_count_closes_the_contour_on_a_slow_static_loop(dc_gain):
    """L(z) = g (1 - p) / (z - p) with a slow pole (p = exp(-3.5e-3 T), like the robot's
    280 s creep) and L(1) = g: the closed-loop pole is p - g (1 - p), outside the unit circle
    exactly when g < -1.  The count must see the curve's end at z = 1 to tell."""
    import control

    T = 1e-3
    p = math.exp(-3.5e-3 * T)
    L = control.ss([[p]], [[1.0]], [[dc_gain * (1.0 - p)]], [[0.0]], T)
    expected = int(abs(p - dc_gain * (1.0 - p)) > 1.0)
    assert expected == int(dc_gain < -1.0)
    assert fr.loop_margins(L).nyquist_unstable_poles == expected, dc_gain


def test_delay_sweep_windows_are_the_runs_of_stable_delays():
    from types import SimpleNamespace

    unstable = set(range(5, 10)) | {20}  # a made-up stability pattern over added delay

    def max_abs_eig(delay=0, delay_axes=()):
        return 1.001 if delay in unstable else 0.999

    swap = SimpleNamespace(max_abs_eig=max_abs_eig, base_params=SimpleNamespace(T=1e-3))
    sw = fr.delay_sweep(swap, "sagittal", range(0, 22))
    assert sw["stable_windows"] == [[0, 4], [10, 19], [21, 21]]
    assert sw["delay_ms"][3] == pytest.approx(3.0)
    assert fr.delay_sweep(swap, "sagittal", range(5, 10))["stable_windows"] == []


@pytest.mark.parametrize("first, max_delay, expected", [
    (23, 200, 23), (47, 200, 47), (1, 200, 1), (150, 200, 150), (200, 200, 200),
    (201, 200, None), (199, 150, None)])
def test_first_unstable_delay_stays_within_its_limit(first, max_delay, expected):
    # A loop unstable from ``first`` periods on: found exactly when first <= max_delay, and
    # never a delay past max_delay (doubling from 128 went to 256 on a 200 limit).
    from types import SimpleNamespace

    tried = []

    def max_abs_eig(delay=0, delay_axes=()):
        tried.append(delay)
        return 1.001 if delay >= first else 0.999

    assert fr.first_unstable_delay(SimpleNamespace(max_abs_eig=max_abs_eig), "sagittal",
                                   max_delay) == expected
    assert max(tried) <= max_delay


def _static_tilt_result(x_cop_per_rad, x_eq, region=(-0.03, 0.10, -0.095, 0.095)):
    """A stand-in linearisation whose board pitch moves x_cop by a static gain [m/rad]."""
    from types import SimpleNamespace

    import control

    D = np.array([[0.0, 0.0], [x_cop_per_rad, 0.0]])  # (waist_pitch, x_cop) <- (pitch, rate)
    G = control.ss(np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((2, 1)), D, 1e-3)
    reduced = SimpleNamespace(state_space=lambda inputs, outputs: G)
    loop = SimpleNamespace(scenario=SimpleNamespace(
        controller=SimpleNamespace(cop_region=list(region))))
    return SimpleNamespace(closed=SimpleNamespace(reduced=lambda: reduced,
                                                  map=SimpleNamespace(loop=loop)),
                           equilibrium=SimpleNamespace(p_cop=np.array([x_eq, 0.0])))


def test_firm_region_amplitude_limit_of_a_static_gain():
    # COP 1.4 cm behind the ankles, 1.6 cm from the rear bound: 0.016 m / (0.01 m/rad) = 1.6 rad
    (r,) = fr.firm_region_amplitude_limit(_static_tilt_result(0.01, -0.014), [0.5])
    assert r["amplitude_limit_deg"] == pytest.approx(math.degrees(1.6), rel=1e-12)
    # nearer the front bound (0.10 m): the front sets the limit
    (r,) = fr.firm_region_amplitude_limit(_static_tilt_result(0.01, 0.095), [0.5])
    assert r["amplitude_limit_deg"] == pytest.approx(math.degrees(0.5), rel=1e-12)
    # resting outside the region: the gate is closed already
    (r,) = fr.firm_region_amplitude_limit(_static_tilt_result(0.01, -0.04), [0.5])
    assert r["amplitude_limit_deg"] == 0.0
    (r,) = fr.firm_region_amplitude_limit(_static_tilt_result(0.0, -0.014), [0.5])
    assert r["amplitude_limit_deg"] == math.inf


@pytest.mark.slow
def test_firm_region_amplitude_limit_is_the_cop_room_over_the_linear_gain(lin, tilts_2deg):
    x_eq = lin.equilibrium.p_cop[0]
    assert -0.03 < x_eq < 0.0, x_eq  # at rest inside the firm region, behind the ankles
    room = min(x_eq - X_COP_MINUS, 0.10 - x_eq)  # region (-0.03, 0.10) m
    for r in tilts_2deg:
        expected = math.degrees(room / r["x_cop"]["gain_lin"])
        assert r["amplitude_limit_deg"] == pytest.approx(expected, rel=1e-9), r["f_hz"]


@pytest.mark.slow
def test_board_tilt_2deg_gate_closes_where_the_linear_model_leaves_the_firm_region(tilts_2deg):
    """The linear model predicts its own validity bound: at 2 deg the gate of eq. (20) stays open
    (all the window) at every frequency where the predicted COP stays inside the firm region,
    and closes for part of the window at every one where it goes beyond the rear bound."""
    firm = [r for r in tilts_2deg if _firm(r)]
    outside = [r for r in tilts_2deg if _outside(r)]
    assert len(firm) >= 2 and len(outside) >= 2, [(r["f_hz"], r["x_cop_lin_min"])
                                                  for r in tilts_2deg]
    for r in firm:
        assert r["gate_closed_fraction"] == 0.0, (r["f_hz"], r["x_cop_range"])
        assert r["x_cop_range"][0] > X_COP_MINUS, (r["f_hz"], r["x_cop_range"])
    for r in outside:
        assert r["gate_closed_fraction"] > 0.0, (r["f_hz"], r["x_cop_range"])
        assert r["x_cop_range"][0] < X_COP_MINUS, (r["f_hz"], r["x_cop_range"])


@pytest.mark.slow
def test_board_tilt_2deg_matches_linear_model_while_the_cop_stays_firm(tilts_2deg):
    """2 deg board pitch: waist pitch and x_cop within 20 %, 20 deg of the linear model at
    every frequency of 0.2-2 Hz where the linear model keeps the COP in the firm region (at
    least four on this robot)."""
    firm = [r for r in tilts_2deg if _firm(r)]
    assert len(firm) >= 4, [(r["f_hz"], r["x_cop_lin_min"]) for r in tilts_2deg]
    assert all(0.2 <= r["f_hz"] <= 2.0 for r in firm)
    assert not any(r["diverged"] for r in firm)
    assert _tilt_ok(firm), _tilt_errors(firm)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "2 deg board pitch with the logic estimator is not linear from 1 to 2 Hz: here (1-period "
    "windows) 1 Hz x_cop gain +17 %, phase -32 deg; 1.5 Hz waist pitch gain +187 %, -51 deg; "
    "2 Hz waist pitch phase +27 deg (x_cop +16 %, -17 deg); with 2 s windows (slopebal margins) "
    "1, 1.5, 2 Hz waist pitch gain +405, +55, +29 %; while 0.2-0.6 Hz agree within 8 %, 8.5 deg "
    "here and 0.2-0.7 Hz within 1.6 %, 0.9 deg with 2 s windows.  The linear model itself puts "
    "the COP (equilibrium -1.34 cm) past the firm-contact bound x_cop^- = -3 cm above 0.82 Hz "
    "(its amplitude limit: 1.98 deg at 1 Hz, 1.69 deg at 2 Hz); there the gate of eq. (20) "
    "closes (24, 51, 26 % of the window at 1, 1.5, 2 Hz) and the COP swings toward the heel "
    "edge (-6.1 cm); the same tilts with the gate always open (always_update) agree within "
    "0.4 %, 0.2 deg, and at 0.2 deg all seven frequencies agree.  "
    "On the rigid variant (flat_balance_rigid: equilibrium COP -0.14 cm, limit below 2 deg above "
    "1.47 Hz) 2 deg agrees up to 1.25 Hz (3.9 %, 2.2 deg) but at 1.5 and 2 Hz the robot rocks "
    "onto its heels (COP at the heel edge, -6.15 cm; gate closed 98-100 %), while with the gate "
    "always open it agrees within 6.6 %, 2.0 deg at 1-2 Hz (COP +-5.5 cm, past the -3 cm bound: "
    "the gate must switch)"))
def test_board_tilt_2deg_matches_linear_model_at_every_frequency(tilts_2deg):
    assert _tilt_ok(tilts_2deg), _tilt_errors(tilts_2deg)


# ---- one period of sensing latency: the rigid variant's lateral loop ------------------------

LATENCY_S = 1e-3  # one controller period, on every sensor (sensors.latency_s)


def _lateral_cop_swing_with_latency(scenario_name: str) -> float:
    """Peak-to-peak lateral COP (F/T) over the last second of 2 s standing with every sensor
    ``LATENCY_S`` late [m]."""
    from slopebal_drake.diagram import build_diagram
    from slopebal_drake.run import simulate

    s = load_scenario(scenario_name)
    s.duration_s = 2.0
    s.sensors.latency_s = LATENCY_S
    result = simulate(build_diagram(s), s.duration_s, progress=False)
    assert not result.fell and result.error is None, (scenario_name, result.error)
    t, cop = result.logs["t"], result.logs["p_cop"]
    return float(np.ptp(cop[1][t >= 1.0]))


@pytest.mark.slow
@pytest.mark.parametrize("name, fixture", [("flat_balance_rigid", "rigid_lin"),
                                           ("flat_balance", "lin")])
def test_one_period_of_latency_analysis_and_simulation_agree(name, fixture, request):
    """The lateral loop's delay margin, from the linear model without latency, says on which
    side of the boundary one period (1 ms) of sensing latency falls, and the simulation with
    it agrees: on the rigid variant the margin is below one period (0.125 ms; the loop crosses
    over at about 200 Hz with a 0.34 dB gain margin: the motor PDs are stiff and nothing in the
    legs gives) and the lateral COP chatters across the soles (more than half the support
    polygon's 0.245 m width, 0.154 m measured); on the series-elastic robot the margin is 22.5 ms
    and the COP stays still (within 1 mm; 5e-7 m measured).  The margin is for a delay of the
    F/T alone and the run delays every sensor: the fast lateral loop is the F/T's."""
    model = request.getfixturevalue(fixture)
    L = fr.axis_loop_transfer(model.open.reduced(), "lateral")
    margin_ms = fr.loop_margins(L, max_abs_eig=model.closed.max_abs_eig()).margins.delay_margin_ms
    swing = _lateral_cop_swing_with_latency(name)
    # outer sole edges, the feet at +-HIP_ROLL_Y
    polygon_width = 2.0 * (robot_model.HIP_ROLL_Y + robot_model.FOOT_Y_HALF)
    if margin_ms < 1e3 * LATENCY_S:
        assert swing > 0.5 * polygon_width, (name, margin_ms, swing)
    else:
        assert swing < 1e-3, (name, margin_ms, swing)
    # the two robots fall on opposite sides (the point of the pair)
    assert (margin_ms < 1e3 * LATENCY_S) == (name == "flat_balance_rigid"), (name, margin_ms)



@pytest.mark.parametrize("period", [1.5e-3, 0.5e-3])
def test_a_controller_period_out_of_step_with_the_plant_is_refused(period):
    """The one-period map is time-invariant only if a period is a whole number of plant steps:
    1.5 ms on 1 ms steps (or 0.5 ms, two ticks per step) is refused before any settling."""
    s = load_scenario("flat_balance")
    assert s.time_step_s == 1e-3
    s.controller.period_s = period
    with pytest.raises(ValueError, match=r"controller.period_s = .* whole multiple .* time_step_s"):
        fr.build_analysis_loop(fr.FullRobotSetup(), scenario=s)


def test_a_controller_period_of_two_plant_steps_is_accepted():
    s = load_scenario("flat_balance")
    s.controller.period_s = 2.0 * s.time_step_s
    fr.check_period_is_whole_plant_steps(s)  # no error: the map over 2 steps is autonomous


def test_settings_apply_to_a_copy_of_the_setups_controller():
    """FullRobotSetup.settings are set after the controller override, on a copy: the setup's
    own ControllerScenario (whose lists a shallow copy would share) is left as it was."""
    controller = load_scenario("flat_balance").controller
    setup = fr.FullRobotSetup(controller=controller, settings=[("controller.K_d[1]", 300.0)])
    assert setup.settings == (("controller.K_d[1]", 300.0),)
    s = fr.analysis_scenario(setup)
    assert s.controller.K_d == [225.0, 300.0]
    assert controller.K_d == [225.0, 400.0]


def test_sag_compensation_lengthens_the_settling_to_six_time_constants():
    """With controller.sag_compensation on, the second settling phase is at least six of its
    time constants (its low-pass within e^-6 of converged), so the equilibrium is one."""
    setup = fr.FullRobotSetup(settle_damped_s=0.1, settle_s=0.1, settings=(
        ("controller.sag_compensation.enabled", 1), ("controller.sag_compensation.time_constant_s",
                                                     0.1)))
    eq = fr.settle(fr.build_analysis_loop(setup), setup)
    assert eq.time == pytest.approx(0.1 + 6 * 0.1)
    plain = setup.replace(settings=())
    assert fr.settle(fr.build_analysis_loop(plain), plain).time == pytest.approx(0.2)


def test_a_ramping_board_lengthens_the_damped_settling_past_its_end():
    """A ramp to 2 deg at 4 deg/s from 1 s (board.ramp_in_s 1.4: one smoothed corner of 0.5
    s) stops at 2.0 s; the damped phase lasts one margin past it, so the equilibrium stands on
    the still, pitched board."""
    setup = fr.FullRobotSetup(settle_damped_s=0.1, settle_s=0.1, settings=(
        ("board.pitch.ramp_to_deg", 2.0), ("board.pitch.ramp_rate_deg_s", 4.0)))
    eq = fr.settle(fr.build_analysis_loop(setup), setup)
    still = 1.0 + 2.0 / 4.0 + min(1.4, 2.0 / 4.0)
    assert eq.time == pytest.approx(still + fr.BOARD_REST_MARGIN_S + 0.1)
    plant = eq.diagram.GetSubsystemByName("plant")
    board_pitch = plant.GetJointByName("board_pitch")
    pc = plant.GetMyContextFromRoot(eq.context)
    assert math.degrees(board_pitch.get_angle(pc)) == pytest.approx(2.0, abs=0.05)
    assert abs(board_pitch.get_angular_rate(pc)) < 1e-3


def test_a_board_that_never_stops_is_refused_naming_its_sinusoids():
    with pytest.raises(ScenarioError, match=r"^board\.pitch\.sinusoids: .* never stops"):
        fr.analysis_scenario(fr.FullRobotSetup(scenario="experiment_II"))


@pytest.mark.parametrize("t", [8.450000000000001, 0.021, 2.5, 33.45])
def test_the_one_period_map_runs_exactly_one_tick_from_any_settling_time(t):
    """A 1 kHz counter stepped as OnePeriodMap steps, from the tick nearest ``t``: one update.
    (Stepped by ``+ 1e-3`` instead, 8.450000000000001 runs none and the tick 0.021 two.)"""
    from pydrake.systems.analysis import InitializeParams, Simulator
    from pydrake.systems.framework import LeafSystem

    class Counter(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareDiscreteState(1)
            self.DeclarePeriodicDiscreteUpdateEvent(1e-3, 0.0, self._tick)

        def _tick(self, context, state):
            state.get_mutable_vector(0).SetAtIndex(0, context.get_discrete_state(0)[0] + 1)

    def ticks(t0, t1):
        counter = Counter()
        context = counter.CreateDefaultContext()
        context.SetTime(t0)
        simulator = Simulator(counter, context)
        simulator.Initialize(InitializeParams(suppress_initialization_events=True))
        simulator.AdvanceTo(t1)
        return context.get_discrete_state(0)[0]

    t0 = fr.on_tick(t, 1e-3)
    assert abs(t0 - t) < 5e-4
    assert fr.on_tick(t0, 1e-3) == t0
    assert ticks(t0, fr.next_tick(t0, 1e-3)) == 1


def test_board_tilts_on_a_slope_are_about_the_slope():
    """Standing at the end of a ramp to 2 deg, a 0.5 deg tilt at 0.5 Hz is simulated about the
    2 deg rest (not from level), and matches the linear model of that equilibrium."""
    setup = fr.FullRobotSetup(settings=(("board.pitch.ramp_to_deg", 2.0),
                                        ("board.pitch.ramp_rate_deg_s", 4.0)))
    lin = fr.linearize_setting(setup, open_loop=False)
    row = fr.board_tilt_response(lin, [0.5], amplitude_deg=0.5)[0]
    assert not row["diverged"]
    assert row["board_pitch_mean_deg"] == pytest.approx(2.0, abs=0.05)
    for name in fr.TILT_OUTPUTS:
        assert row[name]["gain_error"] < 0.2, (name, row[name])
        assert abs(row[name]["phase_error_deg"]) < 20.0, (name, row[name])


def test_on_a_slope_the_neutral_modes_are_told_apart_with_an_added_delay():
    """On a 10 deg slope a slow real mode (about -0.013 1/s) lies 1.3e-5 from the neutral
    ones.  An added F/T delay's states are torques, weighed as the admittance's torque memory
    is (100 h), so the neutral eigenvectors still lean on the robot's position and yaw, and
    the lateral loop's delay sweep goes on past its first unstable delay."""
    setup = fr.FullRobotSetup(settings=(("board.pitch.ramp_to_deg", 10.0),
                                        ("board.pitch.ramp_rate_deg_s", 4.0)))
    swap = fr.GainSwap(fr.linearize_setting(setup, open_loop=False).closed)
    assert swap.max_abs_eig(delay=4, delay_axes=("lateral",)) < 1.0
    assert swap.max_abs_eig(delay=32, delay_axes=("lateral",)) > 1.0


def test_neutral_eigenvalues_that_are_not_there_are_an_error_naming_them():
    names = ["pelvis_x", "pelvis_y", "pelvis_rz_W", "knee"]
    A = np.diag([0.5, 0.6, 1.0, 0.9])
    with pytest.raises(fr.NeutralModeError, match="expected 3 neutral eigenvalues at 1 .* found 1"):
        fr.split_neutral(A, names)


def _lateral_swing_rate(lin, periods: int) -> float:
    """Growth rate [1/s] of the lateral F/T COP's swing after a 0.1 N s lateral push, simulated
    from the equilibrium with only the F/T ``periods`` late: the slope of log(peak |y_cop|) in
    0.1 s windows while it is between 1e-5 and 2e-2 m (before the soles' edges)."""
    setup = fr.FullRobotSetup(settings=(("sensors.latency_s", round(periods * 1e-3, 6)),
                                        ("sensors.latency_signals", "ft")))
    eq = lin.equilibrium
    run = fr.simulate_from_equilibrium(fr.build_analysis_loop(setup), eq, 2.0,
                                       push=(eq.time + 0.1, eq.time + 0.12, np.array([0.0, 5.0])))
    assert not run["diverged"]
    t, y = run["logs"]["t"] - eq.time, run["logs"]["p_cop"][1]
    y = y - np.median(y[t < 0.1])
    mid, peak = [], []
    for a in np.arange(0.2, t[-1] - 0.1, 0.1):
        w = (t >= a) & (t < a + 0.1)
        mid.append(a + 0.05)
        peak.append(np.abs(y[w]).max())
    mid, peak = np.array(mid), np.array(peak)
    sel = (peak > 1e-5) & (peak < 2e-2)
    assert sel.sum() >= 5, peak
    return float(np.polyfit(mid[sel], np.log(peak[sel]), 1)[0])


@pytest.mark.slow
def test_an_ft_latency_either_side_of_the_lateral_delay_margin(lin):
    """With only the F/T late (``sensors.latency_signals: ft``), 3 periods short of the lateral
    loop's first unstable added delay (from the linear model) the swing after a push decays,
    and 3 past it the swing grows at the rate of the linear model with that delay, within 15 %
    (measured: -3.1 1/s; +3.16 against +3.35).  The sagittal margin (48 periods) cannot be
    checked this way: a latency of both axes' F/T past 23 periods sets the lateral loop off
    first (an added delay on one axis' torque checks both margins, below)."""
    swap = fr.GainSwap(lin.closed)
    first = fr.first_unstable_delay(swap, "lateral")
    assert first is not None and 10 < first < 40
    assert _lateral_swing_rate(lin, first - 3) < -1.0
    predicted = math.log(swap.max_abs_eig(delay=first + 3, delay_axes=("lateral",))) / 1e-3
    assert predicted > 1.0
    assert _lateral_swing_rate(lin, first + 3) == pytest.approx(predicted, rel=0.15)


# ---- each delay margin against a simulation with a delay on that axis alone -----------------


@pytest.mark.parametrize("rate", [0.6, -2.5])
def test_the_swing_growth_rate_of_a_known_oscillation(rate):
    """``y = a e^(rate t) sin(2 pi 8.3 t)`` on a slow drift (a push's sway) and an offset: the
    rate comes back within 2 % (measured: 1.0 % and 0.8 %); past 2 cm the swing is clipped,
    as the soles' edges would, and the windows from there on are not fitted."""
    t = np.arange(0.0, 4.0, 2e-3)
    y = (0.3 + 2e-3 * (1.0 - np.exp(-t / 0.8))
         + 3e-3 * np.exp(rate * t) * np.sin(2 * math.pi * 8.3 * t))
    y = np.clip(y - 0.3, -0.021, 0.021)
    fit = fr.swing_growth_rate(t, y, 8.3)
    assert fit["windows"] >= 5
    assert fit["rate_1_s"] == pytest.approx(rate, rel=0.02)
    assert (fit["peak_m"][fit["fitted"]] <= 2e-2).all()
    if rate > 0:  # 2 cm reached at 3.0 s: the clipped windows after it are left out
        assert not fit["fitted"][fit["mid_s"] > 3.1].any()


@pytest.mark.slow
@pytest.mark.parametrize("axis, window", [("lateral", (10, 40)), ("sagittal", (30, 80))])
def test_an_added_delay_either_side_of_each_delay_margin(lin, axis, window):
    """With a delay on one axis' torque alone (``build_diagram(admittance_tau_delay=...)``, the
    loop broken where the delay margin is), 3 periods short of that axis' first unstable delay
    the linear model's crossing mode decays and 3 past it grows, and the simulated swing of
    the axis' COP does the same at the same rate within 5 % (measured: lateral 23 periods,
    -3.514 / +3.351 1/s against -3.523 / +3.350 at 19.1 / 14.9 Hz; sagittal 48 periods,
    -0.2087 / +0.2469 against -0.2089 / +0.2465 at 8.5 / 8.3 Hz)."""
    chk = fr.delay_margin_check(lin, axis)
    first = chk["first_unstable_delay_periods"]
    assert first is not None and window[0] < first < window[1]
    short, past = chk["cases"]
    assert (short["delay_periods"], past["delay_periods"]) == (first - 3, first + 3)
    assert short["predicted_rate_1_s"] < 0.0 < past["predicted_rate_1_s"]
    for case in (short, past):
        assert not case["diverged"]
        assert case["windows"] >= 5
        assert case["simulated_rate_1_s"] == pytest.approx(case["predicted_rate_1_s"], rel=0.05)
    assert chk["agrees"]


def test_a_swing_that_outgrows_the_soles_is_pushed_again_ten_times_softer(lin, monkeypatch):
    """``delay_margin_check`` with the simulation replaced by a linear swing of the tracked
    mode's frequency, amplitude 0.05 m per N s of push, clipped at 2.5 cm, decaying at -2 1/s
    short of the margin and growing at +6 1/s past it: at 0.01 N s the growth reaches 2 cm
    within 3 windows, so that case is run again at 0.001 N s (6 windows) and fitted; the
    decaying one is not run again."""
    calls = []

    def fake_loop(setup, *, admittance_tau_delay):
        return admittance_tau_delay["lateral"]

    def fake_simulate(delay, eq, duration, *, push):
        impulse = float(np.abs(push[2]).max()) * (push[1] - push[0])
        calls.append((delay, round(impulse, 9)))
        rate = 6.0 if delay > first else -2.0
        hz = fr.delay_mode(swap, "lateral", delay, near=crossing)["hz"]
        t = np.arange(0.0, duration, 2e-3)
        y = 0.05 * impulse * np.exp(rate * (t - 0.1)) * np.sin(2 * math.pi * hz * t) * (t > 0.1)
        p_cop = np.vstack([np.zeros_like(t), np.clip(y, -0.025, 0.025)])
        return {"logs": {"t": t + eq.time, "p_cop": p_cop}, "diverged": False}

    swap = fr.GainSwap(lin.closed)
    first = fr.first_unstable_delay(swap, "lateral")
    crossing = fr.delay_mode(swap, "lateral", first)["z"]
    monkeypatch.setattr(fr, "build_analysis_loop", fake_loop)
    monkeypatch.setattr(fr, "simulate_from_equilibrium", fake_simulate)
    chk = fr.delay_margin_check(lin, "lateral")
    assert calls == [(first - 3, 0.01), (first + 3, 0.01), (first + 3, 0.001)]
    short, past = chk["cases"]
    assert (short["impulse_n_s"], past["impulse_n_s"]) == pytest.approx((0.01, 0.001))
    assert short["simulated_rate_1_s"] == pytest.approx(-2.0, rel=0.02)
    assert past["simulated_rate_1_s"] == pytest.approx(6.0, rel=0.02)
    assert chk["agrees"]


def test_a_delay_margin_set_by_no_oscillation_of_the_axis_is_not_checked(lin, monkeypatch):
    """When the axis' least damped oscillation above 1 Hz is still stable at the first
    unstable delay (the delay sets off a real or a slow mode), the rate check does not apply:
    no case is simulated, ``agrees`` is None and a note says why."""
    monkeypatch.setattr(fr, "delay_mode", lambda *a, **k: {"z": 0.99, "rate_1_s": -10.0,
                                                           "hz": 5.0})
    monkeypatch.setattr(fr, "simulate_from_equilibrium", None)  # would fail if called
    chk = fr.delay_margin_check(lin, "lateral")
    assert chk["cases"] == [] and chk["agrees"] is None
    assert "not checked" in chk["note"]


def test_the_delay_check_figure_of_an_axis_no_delay_destabilises_says_so():
    import matplotlib

    matplotlib.use("Agg")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no empty legend
        fig = fr.delay_check_figure({"sagittal": {"cases": [], "trace": {}, "agrees": None,
                                                  "first_unstable_delay_periods": None}})
    assert fig.axes[0].get_title() == ("sagittal: no added delay up to 200 periods "
                                       "destabilises it")


#: What :func:`fr.run_full_margins` (``slopebal margins``' full-robot half) draws.
FULL_MARGINS_FIGURES = {
    *(f"full_{axis}_{kind}.png" for axis in ("sagittal", "lateral")
      for kind in ("bode", "nyquist", "eigenvalues", "map_Kd_Bd", "map_Kd_Bd_eq12",
                   "map_delay")),
    "full_closed_loop_eigenvalues.png", "full_board_tilt.png",
    "full_board_tilt_firm_band.png", "full_push.png", "full_delay_check.png",
    "full_delay_sweep.png",
}


@pytest.mark.slow
def test_run_full_margins_writes_every_figure_and_the_issues_interface(lin, margins, tmp_path):
    """The whole ``slopebal margins`` full-robot pipeline on this module's linearisation, short
    (one tilt frequency, 3 x 3 maps; 60-75 s): every figure its docstring names is a PNG,
    the result is strict JSON (margins.json), each axis carries the issue's four numbers with
    that axis' gains from the scenario file, and its verdicts are the module's checks' ones."""
    import json

    result = fr.run_full_margins(tmp_path, grid=3, freqs_hz=(0.5,), tilt_amplitudes_deg=(2.0,),
                                 lin=lin)
    written = {p.name for p in tmp_path.glob("*.png")}
    assert written == FULL_MARGINS_FIGURES
    for name in written:
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    json.dumps(result, allow_nan=False)
    controller = load_scenario("flat_balance").controller
    for a, axis in enumerate(("lateral", "sagittal")):  # about x, about y
        entry = result[axis]
        for key in ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "max_abs_eig"):
            assert math.isfinite(entry[key]), (axis, key)
        assert (entry["K_d"], entry["B_d"]) == (controller.K_d[a], controller.B_d[a]), axis
        assert entry["gain_margin_db"] == pytest.approx(margins[axis].margins.gain_margin_db)
        assert entry["first_unstable_added_delay_periods"] == math.ceil(
            entry["delay_margin_ms"] / (1e3 * controller.period_s)), axis
        assert result["delay_check"][axis]["agrees"], axis
        assert not result["push"][axis]["diverged"], axis
    assert result["closed_loop"]["max_abs_eig"] < 1.0
    assert result["closed_loop"]["slow_modes_agree"]
    dest = result["destabilising"]["paper_gains"]
    assert dest["max_abs_eig"] > 1.0 and dest["simulation_diverged"]
    (row,) = result["board_tilt"]["2"]
    assert row["f_hz"] == 0.5 and not row["diverged"]
    for out in ("waist_pitch", "x_cop"):
        assert abs(row[out]["gain_error"]) < 0.2 and abs(row[out]["phase_error_deg"]) < 20.0


def test_run_full_margins_refuses_a_linearisation_of_another_setup(lin, tmp_path):
    other = fr.FullRobotSetup(settings=(("controller.K_d[1]", 300.0),))
    with pytest.raises(ValueError, match="lin must be linearize_setting"):
        fr.run_full_margins(tmp_path / "m", setup=other, lin=lin)
    assert not (tmp_path / "m").exists()

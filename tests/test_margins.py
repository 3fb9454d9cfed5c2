"""Margins, closed-loop eigenvalues and stability maps (python-control) of discrete loops.

Known answers are computed here: a discrete integrator loop in closed form, and the reduced
model's state space derived by hand in ``test_reduced_model.hand_state_space``.  Analysis and
nonlinear simulation must agree on which side of the stability boundary each setting falls.
"""

import json
import math

import control
import numpy as np
import pytest
from test_reduced_model import hand_state_space

from slopebal_drake.analysis.margins import (
    closed_loop_eigenvalues,
    closed_loop_matrix,
    compute_margins,
    loop_transfer,
    max_abs_eig,
    reduced_loop_transfer,
    run_reduced_margins,
    with_delay,
    write_margins_json,
)
from slopebal_drake.analysis.reduced_model import ReducedModelParams, simulate_reduced
from slopebal_drake.systems.discrete_admittance import AdmittanceParams

RNG_SEED = 20240918
T = 1e-3


def _hand_loop(p, delay=0):
    """Loop transfer L = -G of the hand-derived open loop (broken at the admittance's tau)."""
    A, B, C = hand_state_space(p, delay=delay, input_name="tau_in")
    return control.ss(A, B, -C, np.zeros((1, 1)), p.T)


def _stable(B_d=None, **changes):
    p = ReducedModelParams()
    return p.replace(B_d=0.6 * math.sqrt(p.K_d * p.I) if B_d is None else B_d, **changes)


def _grows(log, window=1.0):
    """max |q| over the last `window` seconds divided by that over the first."""
    q, n = np.abs(log["q"]), int(round(window / T))
    return q[-n:].max() / q[:n].max()


# ---- the margin code on a loop with a known answer ---------------------------------------------


def test_margins_of_a_delayed_discrete_integrator_loop():
    """L = k / (z (z - 1)): GM = 1/k at w T = pi/3, PM = 90 deg - 1.5 w_c T, |poles| = sqrt(k)."""
    k = 0.5
    L = control.tf([k], [1.0, -1.0, 0.0], T)
    m = compute_margins(control.ss(L))
    # phase of L(e^{jwT}) = -(3 w T / 2 + pi / 2); |e^{j w T} - 1| = 2 sin(w T / 2).
    w_pc = math.pi / 3.0 / T
    w_c = 2.0 / T * math.asin(k / 2.0)
    pm = 90.0 - math.degrees(1.5 * w_c * T)
    assert m.gain_margin_db == pytest.approx(20 * math.log10(1.0 / k), rel=1e-6)
    assert m.phase_crossover_rad_s == pytest.approx(w_pc, rel=1e-6)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-6)
    assert m.gain_crossover_rad_s == pytest.approx(w_c, rel=1e-6)
    assert m.delay_margin_ms == pytest.approx(1e3 * math.radians(pm) / w_c, rel=1e-6)
    assert m.max_abs_eig == pytest.approx(math.sqrt(k), rel=1e-12)  # z^2 - z + k = 0
    assert m.stable



def test_a_negative_static_gain_is_a_phase_crossing_at_dc(destabilising_gain):
    """L = -c (1 - a) / (z - a): L(1) = -c on the negative real axis, the phase at +-180 deg
    from w = 0 on and nowhere crossing it, so python-control's crossing searches see no phase
    crossover; the gain 1/c puts a closed-loop pole at z = 1 (1 + k L(1) = 0): GM = 1/c at
    w = 0, on both margin routes, and it is the destabilising gain found from eigenvalues."""
    from slopebal_drake.analysis.full_robot import loop_margins

    c, a = 0.4, 0.9
    L = control.ss(control.tf([-c * (1 - a)], [1.0, -a], T))
    expected = 20 * math.log10(1.0 / c)  # 7.96 dB
    for m in (compute_margins(L), loop_margins(L).margins):
        assert m.stable
        assert m.gain_margin_db == pytest.approx(expected, rel=1e-9)
        assert m.phase_crossover_rad_s == 0.0
    assert 20 * math.log10(destabilising_gain(L)) == pytest.approx(expected, abs=1e-5)


@pytest.mark.parametrize("axis", ["y", "x"])
@pytest.mark.parametrize("zeta", [0.3, 0.45])
def test_reduced_gain_margin_is_the_destabilising_gain(axis, zeta, destabilising_gain):
    """On the reduced model (stable settings), the reported gain margin is the loop-gain factor
    at which the eigenvalues leave the unit circle, whichever crossing (DC or high frequency)
    sets it."""
    p = ReducedModelParams.paper(axis)
    p = p.replace(B_d=2 * zeta * math.sqrt(p.K_d * p.I))
    L = reduced_loop_transfer(p, method="closed_form")
    m = compute_margins(L)
    assert m.stable
    assert m.gain_margin_db == pytest.approx(20 * math.log10(destabilising_gain(L)), abs=1e-3)


def test_disk_margins_of_the_integrator_loop():
    """Balanced disk margin of L = k / (z (z - 1)): alpha = 1 / max |(S - T) / 2| with
    (S - T) / 2 = (z^2 - z - k) / (2 (z^2 - z + k)) on the unit circle (a dense grid here);
    gain (2 + alpha) / (2 - alpha), phase 2 atan(alpha / 2); never beyond the classical
    margins (a gain-only or phase-only change is one of the disk's simultaneous changes)."""
    k = 0.5
    L = control.ss(control.tf([k], [1.0, -1.0, 0.0], T))
    theta = np.linspace(1e-9, math.pi, 2_000_001)
    z = np.exp(1j * theta)
    alpha = 1.0 / np.max(np.abs((z * z - z - k) / (2.0 * (z * z - z + k))))
    m = compute_margins(L)  # on the default 3000-point grid
    assert m.disk_margin == pytest.approx(alpha, rel=1e-4)
    assert m.disk_gain_margin_db == pytest.approx(20 * math.log10((2 + alpha) / (2 - alpha)),
                                                  rel=1e-4)
    assert m.disk_phase_margin_deg == pytest.approx(math.degrees(2 * math.atan(alpha / 2)),
                                                    rel=1e-4)
    assert 0 < m.disk_gain_margin_db <= m.gain_margin_db
    assert 0 < m.disk_phase_margin_deg <= m.phase_margin_deg



def test_disk_margin_of_a_lightly_damped_loop_is_not_beyond_the_classical_one():
    """The reduced model at damping ratio 0.3 has a narrow resonance (~180 rad/s): the disk
    margin on the default grid must agree with a 300 000-point grid (the peak found, not
    stepped over) and stay inside the classical gain margin."""
    p = ReducedModelParams.paper("y")
    L = reduced_loop_transfer(p.replace(B_d=0.6 * math.sqrt(p.K_d * p.I)), method="closed_form")
    m = compute_margins(L)
    dense = np.geomspace(1e-3, 0.9999 * math.pi / T, 300_000)
    alpha, _gm, _pm = control.disk_margins(L, dense, skew=0.0)
    assert m.disk_margin == pytest.approx(float(alpha), rel=1e-4)
    assert m.disk_gain_margin_db <= m.gain_margin_db


def test_disk_margins_are_zero_on_an_unstable_loop():
    """k = 1.2 puts the poles of z^2 - z + k outside the unit circle: no margin to report."""
    m = compute_margins(control.ss(control.tf([1.2], [1.0, -1.0, 0.0], T)))
    assert not m.stable
    assert (m.disk_margin, m.disk_gain_margin_db, m.disk_phase_margin_deg) == (0.0, 0.0, 0.0)


def test_loop_transfer_closes_as_a_wire():
    """With u = +y (a wire), feedback(L = -G, 1) has the state matrix A + B C (D = 0)."""
    rng = np.random.default_rng(RNG_SEED)
    A = rng.normal(size=(4, 4)) * 0.3
    B, C = rng.normal(size=(4, 1)), rng.normal(size=(1, 4))
    L = loop_transfer((A, B, C, np.zeros((1, 1)), T), feedback_sign=+1.0)
    np.testing.assert_allclose(closed_loop_matrix(L), A + B @ C, atol=1e-14)
    expected = np.sort_complex(np.linalg.eigvals(A + B @ C))
    np.testing.assert_allclose(np.sort_complex(closed_loop_eigenvalues(L)), expected, atol=1e-10)


def test_with_delay_equals_the_sensing_delay_loop():
    """L z^-3 (with_delay) has the closed-loop eigenvalues of the loop with 3 samples on the F/T."""
    p = _stable()
    got = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(with_delay(_hand_loop(p), 3))))
    expected = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(_hand_loop(p, delay=3))))
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)


# ---- the reduced model: Drake linearisation vs hand derivation ---------------------------------


def _assert_margins_equal(a, b, rtol=1e-6):
    for field in ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "max_abs_eig",
                  "gain_crossover_rad_s", "phase_crossover_rad_s"):
        x, y = getattr(a, field), getattr(b, field)
        if math.isfinite(y):
            assert x == pytest.approx(y, rel=rtol, abs=1e-12), field
        else:
            assert not math.isfinite(x), field
    assert a.stable == b.stable


@pytest.mark.parametrize(
    "params",
    [ReducedModelParams.paper("y"), ReducedModelParams.paper("x"), _stable()],
    ids=["paper_sagittal", "paper_lateral", "stable_sagittal"],
)
def test_margins_of_drake_linearisation_equal_hand_state_space(params):
    """GM, PM, DM, max|z| from the Drake diagram equal those of the hand-derived state space."""
    _assert_margins_equal(compute_margins(reduced_loop_transfer(params)),
                          compute_margins(_hand_loop(params)))


@pytest.mark.parametrize("B_d", [10.0, 20.0])
def test_delay_margin_predicts_the_destabilising_sensing_delay(B_d):
    """floor(DM / T) samples of F/T delay keep the Drake loop stable, one more destabilises it."""
    p = _stable(B_d=B_d)
    dm = compute_margins(reduced_loop_transfer(p)).delay_margin_ms * 1e-3
    d_ok = math.floor(dm / p.T)
    assert dm / p.T - d_ok > 0.01  # not on the boundary
    assert max_abs_eig(reduced_loop_transfer(p, sensing_delay_periods=d_ok)) < 1.0
    assert max_abs_eig(reduced_loop_transfer(p, sensing_delay_periods=d_ok + 1)) > 1.0


# ---- analysis and simulation agree on the side of the boundary ---------------------------------


def test_stable_setting_converges_in_simulation():
    """zeta 0.3, no added delay: max|z| < 1 and the nonlinear loop settles after an impulse."""
    p = _stable()
    assert max_abs_eig(reduced_loop_transfer(p)) < 1.0
    assert _grows(simulate_reduced(p, 6.0, impulse=1.0)) < 0.02


def test_large_sensing_delay_diverges_in_simulation():
    """zeta 0.3 with 10 samples of F/T delay: max|z| > 1 and the nonlinear loop diverges."""
    p = _stable()
    assert max_abs_eig(reduced_loop_transfer(p, sensing_delay_periods=10)) > 1.0
    assert _grows(simulate_reduced(p, 6.0, impulse=1.0, sensing_delay_periods=10)) > 10.0


@pytest.mark.parametrize("axis", ["y", "x"])
def test_paper_gains_unstable_in_analysis_and_simulation(axis):
    """The paper's gains: max|z| > 1 and the nonlinear loop diverges (the two agree)."""
    p = ReducedModelParams.paper(axis)
    assert max_abs_eig(reduced_loop_transfer(p)) > 1.0
    assert _grows(simulate_reduced(p, 6.0, impulse=1.0)) > 2.0


@pytest.mark.xfail(
    strict=True,
    reason="measured: max|z| = 1.00145 (sagittal 110/50) and 1.00601 (lateral 225/135); "
    "the loop is stable only for B_d < sqrt(K_d I) to first order in T (the fast mode), i.e. "
    "B_d < 32.9 / 47.0 N m s/rad (32.8 / 46.9 at T = 1 ms)",
)
@pytest.mark.parametrize("axis", ["y", "x"])
def test_paper_gains_are_stable(axis):
    """The paper's gains give max|z| < 1 in the reduced model."""
    assert max_abs_eig(reduced_loop_transfer(ReducedModelParams.paper(axis))) < 1.0


def test_negative_damping_is_unstable():
    """B_d < 0: max|z| > 1 (hand state space); the Drake block refuses B_d <= 0 outright."""
    assert max_abs_eig(_hand_loop(_stable(B_d=-10.0))) > 1.0
    with pytest.raises(ValueError, match="B_d"):
        _stable(B_d=-10.0).admittance_params()
    assert isinstance(_stable().admittance_params(), AdmittanceParams)


@pytest.mark.parametrize("axis", ["y", "x"])
@pytest.mark.parametrize("K_d_over_K_s", [0.075, 0.45, 1.0, 1.5])
def test_stability_boundary_is_damping_ratio_one_half(K_d_over_K_s, axis):
    """Measured boundary: stable at zeta 0.45, unstable at 0.55, on both sides of K_d = K_s."""
    p = ReducedModelParams.paper(axis)
    K_d = K_d_over_K_s * p.K_s

    def rho(zeta):
        return max_abs_eig(_hand_loop(p.replace(K_d=K_d, B_d=2 * zeta * math.sqrt(K_d * p.I))))

    assert rho(0.45) < 1.0 < rho(0.55)


def test_stiffness_mismatch_eats_the_gain_margin():
    """The plant's K_s 1 % above the controller's destabilises a stable setting (GM 0.03 dB)."""
    p = _stable(B_d=20.0)
    assert compute_margins(reduced_loop_transfer(p, method="closed_form")).gain_margin_db < 0.1
    assert max_abs_eig(reduced_loop_transfer(p, method="closed_form")) < 1.0
    stiffer = p.replace(K_s_plant=1.01 * p.K_s)
    assert max_abs_eig(reduced_loop_transfer(stiffer, method="closed_form")) > 1.0


# ---- outputs -----------------------------------------------------------------------------------


def test_run_reduced_margins_writes_entries_and_plots(tmp_path):
    """Both axes get the four margins.json keys (finite) and the PNGs are written."""
    result = run_reduced_margins(tmp_path, grid=7)
    assert set(result) == {"sagittal", "lateral"}
    for axis, entry in result.items():
        for key in ("gain_margin_db", "phase_margin_deg", "delay_margin_ms", "max_abs_eig",
                    "fast_mode_growth_rate_per_s", "fast_mode_frequency_hz",
                    "fast_mode_growth_rate_asymptote_per_s"):
            assert isinstance(entry[key], float) and math.isfinite(entry[key]), (axis, key)
        # the fast mode is the unstable one at the paper's gains: it carries max |z|.
        growth = entry["fast_mode_growth_rate_per_s"]
        assert growth > 0 and math.exp(growth * T) == pytest.approx(entry["max_abs_eig"], rel=1e-9)
        for kind in ("bode", "nyquist", "eigenvalues", "map_Kd_Bd", "map_delay"):
            assert (tmp_path / f"reduced_{axis}_{kind}.png").stat().st_size > 1000
    path = write_margins_json(tmp_path, reduced=result)
    write_margins_json(tmp_path, full={"sagittal": {}})
    data = json.loads(path.read_text())
    assert data["reduced"] == json.loads(json.dumps(result)) and "full" in data

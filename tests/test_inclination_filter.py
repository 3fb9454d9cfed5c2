"""InclinationFilter on its ports: the -3 dB point is measured by running sinusoids through the
system's discrete updates, and cross-checked on Drake's linearisation of the system."""

import math

import numpy as np
import pytest
from pydrake.systems.primitives import Linearize

from slopebal_drake.systems import FilterParams, InclinationFilter, load_params

RNG_SEED = 808


def _run(s, u_seq, ctx=None):
    """Feed u(n) (N x 2) through the updates; return the outputs (N x 2) after each update."""
    ctx = s.CreateDefaultContext() if ctx is None else ctx
    y, y_dot = [], []
    for u in u_seq:
        s.get_alpha_est_input_port().FixValue(ctx, u)
        xd = s.EvalUniquePeriodicDiscreteUpdate(ctx)
        ctx.SetDiscreteState(0, xd.get_vector(0).CopyToVector())
        y.append(s.get_alpha_filter_output_port().Eval(ctx).copy())
        y_dot.append(s.get_alpha_filter_dot_output_port().Eval(ctx).copy())
    return np.array(y), np.array(y_dot)


def _measured_gain_db(s, f_hz, periods=12, settle=4):
    """Amplitude ratio (dB) of the steady-state output to a unit sine, by least squares."""
    T = s.params.T
    n_per = round(1.0 / (f_hz * T))
    f_hz = 1.0 / (n_per * T)  # an integer number of samples per period
    n = n_per * (periods + settle)
    t = np.arange(n) * T
    u = np.sin(2 * math.pi * f_hz * t)
    y, _ = _run(s, np.column_stack([u, 0.5 * u]))
    keep = slice(n_per * settle, n)
    basis = np.column_stack([np.sin(2 * math.pi * f_hz * t[keep]), np.cos(2 * math.pi * f_hz *
                                                                          t[keep])])
    gains = []
    for axis, amp in ((0, 1.0), (1, 0.5)):
        coef, *_ = np.linalg.lstsq(basis, y[keep, axis], rcond=None)
        gains.append(20 * math.log10(np.hypot(*coef) / amp))
    assert gains[0] == pytest.approx(gains[1], abs=1e-9)
    return f_hz, gains[0]


def test_ports():
    s = InclinationFilter()
    assert (s.get_input_port(0).get_name(), s.get_input_port(0).size()) == ("alpha_est", 2)
    assert [(s.get_output_port(i).get_name(), s.get_output_port(i).size()) for i in range(2)] == [
        ("alpha_filter", 2),
        ("alpha_filter_dot", 2),
    ]
    assert not s.HasAnyDirectFeedthrough()
    assert s.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == pytest.approx(1e-3)
    assert s.params.cutoff_hz == 8.0


def test_minus_3_db_at_8_hz_by_simulation():
    s = InclinationFilter()
    f, g = _measured_gain_db(s, 8.0)
    assert f == pytest.approx(8.0, rel=0.01)  # 125 samples per period: exactly 8 Hz
    assert abs(g - 20 * math.log10(1 / math.sqrt(2))) < 0.3, g
    # Low-pass shape: near 0 dB well below the cutoff, about -20 dB/decade above it.
    assert abs(_measured_gain_db(s, 0.5, periods=2, settle=1)[1]) < 0.05
    assert _measured_gain_db(s, 80.0)[1] == pytest.approx(-20.0, abs=0.5)


def test_minus_3_db_from_the_linearised_system():
    """Drake's Linearize gives the difference equation; evaluate its H(e^{jwT}) at the cutoff."""
    for fc, T in ((8.0, 1e-3), (3.0, 1e-3), (8.0, 5e-3)):
        s = InclinationFilter(FilterParams(cutoff_hz=fc, T=T))
        ctx = s.CreateDefaultContext()
        s.get_alpha_est_input_port().FixValue(ctx, [0.0, 0.0])
        lin = Linearize(s, ctx, input_port_index=s.get_alpha_est_input_port().get_index(),
                        output_port_index=s.get_alpha_filter_output_port().get_index())
        assert lin.time_period() == pytest.approx(T)
        z = np.exp(1j * 2 * math.pi * fc * T)
        A, B, C, D = lin.A(), lin.B(), lin.C(), lin.D()
        H = C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D
        gain_db = 20 * np.log10(abs(H[0, 0]))
        assert abs(H[0, 1]) < 1e-12 and abs(H[1, 0]) < 1e-12
        assert abs(gain_db + 3.0103) < 0.3, (fc, T, gain_db)
        H0 = C @ np.linalg.solve(np.eye(A.shape[0]) - A, B) + D  # DC gain 1
        np.testing.assert_allclose(H0, np.eye(2), atol=1e-12)


def test_rate_is_the_backward_difference_of_the_output():
    rng = np.random.default_rng(RNG_SEED)
    for T in (1e-3, 2e-3):
        s = InclinationFilter(FilterParams(T=T))
        u = np.cumsum(rng.normal(0, 0.01, size=(400, 2)), axis=0)
        u[::37] += rng.normal(0, 0.1, size=(len(u[::37]), 2))  # the estimator's jumps
        y, y_dot = _run(s, u)
        np.testing.assert_allclose(y_dot[1:], np.diff(y, axis=0) / T, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(y_dot[0], y[0] / T, rtol=1e-12)  # from y(-1) = init = 0


def test_step_response_and_initial_state():
    s = InclinationFilter(FilterParams(alpha_filter_init=(0.1, -0.1)))
    ctx = s.CreateDefaultContext()
    np.testing.assert_array_equal(s.get_alpha_filter_output_port().Eval(ctx), [0.1, -0.1])
    np.testing.assert_array_equal(s.get_alpha_filter_dot_output_port().Eval(ctx), [0.0, 0.0])
    s.set_initial_state(ctx, [0.0, 0.0])
    y, _ = _run(s, np.tile([1.0, 2.0], (200, 1)), ctx)
    tau = 1 / (2 * math.pi * 8.0)  # continuous time constant [s]
    n63 = np.argmax(y[:, 0] >= 1 - math.exp(-1))  # 63 % after about tau / T samples
    assert abs(n63 + 1 - tau / 1e-3) <= 1.0
    np.testing.assert_allclose(y[-1], [1.0, 2.0], atol=1e-4)


def test_scalar_conversion_keeps_the_update_and_its_derivative():
    """On AutoDiff, y(n+1) = a y(n) + (1 - a) u(n) with a = exp(-w_c T): the same next state as
    in float, and d y(n+1) / d u(n) = 1 - a on each axis (the other axis: 0)."""
    from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff

    s = InclinationFilter()
    ad = s.ToAutoDiffXd()
    assert s.ToSymbolicMaybe() is not None
    u, x = np.array([0.1, -0.2]), np.array([0.03, -0.01, 0.02, 0.0])
    ctx, ctx_ad = s.CreateDefaultContext(), ad.CreateDefaultContext()
    ctx.SetDiscreteState(0, x)
    s.get_alpha_est_input_port().FixValue(ctx, u)
    ctx_ad.SetDiscreteState(0, InitializeAutoDiff(x, np.zeros((4, 2))))  # d x / d u = 0
    ad.get_alpha_est_input_port().FixValue(ctx_ad, InitializeAutoDiff(u))
    next_x = s.EvalUniquePeriodicDiscreteUpdate(ctx).get_vector(0).CopyToVector()
    next_ad = ad.EvalUniquePeriodicDiscreteUpdate(ctx_ad).get_vector(0).CopyToVector()
    a = math.exp(-2.0 * math.pi * 8.0 * 1e-3)
    np.testing.assert_allclose(next_x[:2], a * x[:2] + (1.0 - a) * u, atol=1e-15)
    np.testing.assert_allclose(ExtractValue(next_ad).ravel(), next_x, atol=1e-15)
    np.testing.assert_allclose(ExtractGradient(next_ad)[:2], (1.0 - a) * np.eye(2), atol=1e-15)


@pytest.mark.parametrize(
    "kwargs",
    [dict(cutoff_hz=0.0), dict(cutoff_hz=-8.0), dict(cutoff_hz=500.0), dict(cutoff_hz=900.0),
     dict(cutoff_hz=300.0, T=2e-3), dict(cutoff_hz=float("nan")), dict(cutoff_hz=None),
     dict(cutoff_hz="8 Hz")],
)
def test_bad_cutoff(kwargs):
    with pytest.raises(ValueError, match="cutoff_hz"):
        FilterParams(**kwargs)


def test_bad_period_and_yaml():
    with pytest.raises(ValueError, match=r"FilterParams\.T "):
        FilterParams(T=0.0)
    assert load_params(FilterParams, data="cutoff_hz: 4.0").cutoff_hz == 4.0

"""DiscreteAdmittance (eqs. 11-15) on its ports, against the equations written out here.

The reference recursion is not (11)/(12) copied from the package: each step solves the torque
balance (5) for theta_d(i), with q and q_dot from (8) (errata: tau_dot in the second line), the
backward difference (10) for theta_d_dot and tau_dot, and tau_g from (14) (errata: K_s).  The
paper notes show this is what (11) with (12) must equal.
"""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from slopebal_drake.systems import AdmittanceParams, DiscreteAdmittance, load_params

RNG_SEED = 20240611


def _random_params(rng, compliant=True, K_s=None):
    K_d = rng.uniform([150.0, 60.0], [300.0, 200.0])
    B_d = rng.uniform([80.0, 20.0], [200.0, 100.0])
    if K_s is None:
        K_s = K_d * rng.uniform(1.5, 10.0, size=2)
    return AdmittanceParams(
        K_d=K_d,
        B_d=B_d,
        K_s=K_s,
        m=rng.uniform(20.0, 40.0),
        l=rng.uniform(0.4, 0.7),
        T=rng.choice([1e-3, 2e-3, 5e-4]),
        compliant=compliant,
    )


def _theta_from_torque_balance(p, axis, theta_prev, tau, tau_prev, q0, q0_dot, alpha):
    """theta_d(i) solving eq. (5) with (8), (10), (14); affine in theta, so two evaluations."""
    K_d, B_d, K_s = p.K_d[axis], p.B_d[axis], p.K_s[axis]
    tau_dot = (tau - tau_prev) / p.T
    tau_g = p.m * p.g * p.l * math.sin(theta_prev - tau / K_s + alpha)

    def residual(theta):
        q = theta - tau / K_s  # (8), first line
        q_dot = (theta - theta_prev) / p.T - tau_dot / K_s  # (8) second line (errata), (10)
        return tau_g + K_s * (theta - q) - K_d * (q0 - q) - B_d * (q0_dot - q_dot)  # (5)

    r0, r1 = residual(0.0), residual(1.0)
    return -r0 / (r1 - r0)


def _theta_stiff(p, axis, theta_prev, tau, q0, q0_dot, alpha):
    """theta_d(i) of the stiff robot: K_d theta + B_d theta_dot = A, A from (13), (10)."""
    K_d, B_d = p.K_d[axis], p.B_d[axis]
    tau_g = p.m * p.g * p.l * math.sin(theta_prev + alpha)  # (14) with K_s -> inf
    A = K_d * q0 + B_d * q0_dot - tau - tau_g  # (13)
    return (A + B_d / p.T * theta_prev) / (K_d + B_d / p.T)


def _fix(system, context, tau, q0, q0_dot, alpha):
    system.get_tau_input_port().FixValue(context, tau)
    system.get_q0_input_port().FixValue(context, q0)
    system.get_q0_dot_input_port().FixValue(context, q0_dot)
    system.get_alpha_input_port().FixValue(context, alpha)


def _step(system, context):
    """One periodic discrete update, written back into the context."""
    xd = system.EvalUniquePeriodicDiscreteUpdate(context)
    context.SetDiscreteState(0, xd.get_vector(0).CopyToVector())


def _random_sequence(rng, n):
    return dict(
        tau=rng.normal(0.0, 8.0, size=(n, 2)),
        q0=rng.uniform(-0.3, 0.3, size=(n, 2)),
        q0_dot=rng.normal(0.0, 0.5, size=(n, 2)),
        alpha=rng.uniform(-0.35, 0.35, size=(n, 2)),
    )


def test_ports_names_sizes_and_no_feedthrough():
    """Inputs tau, q0, q0_dot, alpha (2 each); outputs theta_d 2, p_BCom_d 3; state output."""
    s = DiscreteAdmittance()
    assert [(s.get_input_port(i).get_name(), s.get_input_port(i).size()) for i in range(4)] == [
        ("tau", 2),
        ("q0", 2),
        ("q0_dot", 2),
        ("alpha", 2),
    ]
    assert [(s.get_output_port(i).get_name(), s.get_output_port(i).size()) for i in range(2)] == [
        ("theta_d", 2),
        ("p_BCom_d", 3),
    ]
    assert s.get_tau_input_port().get_index() == s.GetInputPort("tau").get_index()
    assert s.get_alpha_input_port().get_index() == 3
    assert s.get_theta_d_output_port().get_index() == 0
    assert s.get_p_BCom_d_output_port().get_index() == 1
    assert not s.HasAnyDirectFeedthrough()
    period = s.GetUniquePeriodicDiscreteUpdateAttribute()
    assert period is not None and period.period_sec() == pytest.approx(1e-3)


def test_defaults_are_the_papers_gains():
    p = DiscreteAdmittance().params
    assert p.K_d == (225.0, 110.0) and p.B_d == (135.0, 50.0)
    assert p.T == 1e-3 and p.compliant
    assert all(kd < ks for kd, ks in zip(p.K_d, p.K_s, strict=True))


def test_compliant_recursion_matches_torque_balance_on_random_sequences():
    """(11)+(12)+(14) through the system's updates vs. eq. (5) solved per step (2 x 600 steps)."""
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(12):
        p = _random_params(rng)
        s = DiscreteAdmittance(p)
        ctx = s.CreateDefaultContext()
        theta0 = rng.uniform(-0.1, 0.1, size=2)
        tau0 = rng.normal(0.0, 5.0, size=2)
        s.set_initial_state(ctx, theta_d=theta0, tau=tau0)
        seq = _random_sequence(rng, 50)
        theta_ref, tau_prev = theta0.copy(), tau0.copy()
        for i in range(50):
            u = {k: v[i] for k, v in seq.items()}
            _fix(s, ctx, **u)
            _step(s, ctx)
            for a in range(2):
                theta_ref[a] = _theta_from_torque_balance(
                    p, a, theta_ref[a], u["tau"][a], tau_prev[a], u["q0"][a],
                    u["q0_dot"][a], u["alpha"][a],
                )
            tau_prev = u["tau"].copy()
            out = s.get_theta_d_output_port().Eval(ctx)
            np.testing.assert_allclose(out, theta_ref, rtol=1e-9, atol=1e-12)


def test_stiff_formula_13_and_the_limit_K_s_to_infinity():
    """compliant=False follows (13); compliant=True with K_s -> inf converges to it."""
    rng = np.random.default_rng(RNG_SEED + 1)
    for _ in range(6):
        p_stiff = _random_params(rng, compliant=False)
        stiff = DiscreteAdmittance(p_stiff)
        huge = DiscreteAdmittance(
            AdmittanceParams(**{**p_stiff.__dict__, "compliant": True, "K_s": (1e10, 1e10)})
        )
        c_stiff, c_huge = stiff.CreateDefaultContext(), huge.CreateDefaultContext()
        seq = _random_sequence(rng, 50)
        theta_ref = np.zeros(2)
        for i in range(50):
            u = {k: v[i] for k, v in seq.items()}
            for s, c in ((stiff, c_stiff), (huge, c_huge)):
                _fix(s, c, **u)
                _step(s, c)
            for a in range(2):
                theta_ref[a] = _theta_stiff(
                    p_stiff, a, theta_ref[a], u["tau"][a], u["q0"][a], u["q0_dot"][a],
                    u["alpha"][a],
                )
            th_stiff = stiff.get_theta_d_output_port().Eval(c_stiff)
            th_huge = huge.get_theta_d_output_port().Eval(c_huge)
            np.testing.assert_allclose(th_stiff, theta_ref, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(th_huge, theta_ref, rtol=0.0, atol=1e-6)


def test_com_reference_eq_15():
    """p_BCom_d from the state theta_d by (15) as printed (cos(atan2(.)))."""
    rng = np.random.default_rng(RNG_SEED + 2)
    p = AdmittanceParams(l=0.61)
    s = DiscreteAdmittance(p)
    ctx = s.CreateDefaultContext()
    for _ in range(300):
        th = rng.uniform(-0.5, 0.5, size=2)
        s.set_initial_state(ctx, theta_d=th)
        t_x, t_y = math.tan(th[0]), math.tan(th[1])
        z = p.l * math.cos(math.atan2(math.sqrt(t_x**2 + t_y**2), 1.0))
        expected = [z * t_y, z * math.tan(-th[0]), z]
        got = s.get_p_BCom_d_output_port().Eval(ctx)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(s.get_theta_d_output_port().Eval(ctx), th, atol=0.0)
    # Signs (paper notes): theta^y > 0 leans forward (+x); theta^x > 0 toward -y.
    s.set_initial_state(ctx, theta_d=[0.0, 0.1])
    assert s.get_p_BCom_d_output_port().Eval(ctx)[0] > 0
    s.set_initial_state(ctx, theta_d=[0.1, 0.0])
    assert s.get_p_BCom_d_output_port().Eval(ctx)[1] < 0


def test_initial_state_from_params_and_simulator_period():
    """theta_d_init / tau_init are the default state; a Simulator fires one update per T."""
    p = AdmittanceParams(theta_d_init=(0.01, -0.02), tau_init=(1.0, -2.0), T=2e-3)
    s = DiscreteAdmittance(p)
    ctx = s.CreateDefaultContext()
    np.testing.assert_array_equal(s.get_theta_d_output_port().Eval(ctx), [0.01, -0.02])
    u = dict(tau=[1.5, -2.5], q0=[0.02, -0.01], q0_dot=[0.0, 0.1], alpha=[0.05, 0.1])
    _fix(s, ctx, **u)
    sim = Simulator(s, ctx)
    sim.AdvanceTo(10.5 * p.T)  # updates at t = 0, T, ..., 10 T: 11 of them
    theta, tau_prev = np.array(p.theta_d_init), np.array(p.tau_init)
    for _ in range(11):
        theta = np.array([
            _theta_from_torque_balance(p, a, theta[a], u["tau"][a], tau_prev[a], u["q0"][a],
                                       u["q0_dot"][a], u["alpha"][a])
            for a in range(2)
        ])
        tau_prev = np.array(u["tau"])
    np.testing.assert_allclose(s.get_theta_d_output_port().Eval(ctx), theta, rtol=1e-10)


def test_static_equilibrium_upright():
    """On flat ground, q0 = 0 and tau = -tau_g balancing an upright COM: theta_d stays 0."""
    s = DiscreteAdmittance()
    ctx = s.CreateDefaultContext()
    _fix(s, ctx, tau=[0.0, 0.0], q0=[0.0, 0.0], q0_dot=[0.0, 0.0], alpha=[0.0, 0.0])
    for _ in range(20):
        _step(s, ctx)
    np.testing.assert_array_equal(s.get_theta_d_output_port().Eval(ctx), [0.0, 0.0])
    np.testing.assert_allclose(s.get_p_BCom_d_output_port().Eval(ctx), [0, 0, s.params.l])


def test_scalar_conversion():
    """ToAutoDiffXd works and gives the float system's numbers; derivatives of (15) exist at 0."""
    s = DiscreteAdmittance()
    ad = s.ToAutoDiffXd()
    assert ad is not None and s.ToAutoDiffXdMaybe() is not None
    assert s.ToSymbolicMaybe() is not None
    c, c_ad = s.CreateDefaultContext(), ad.CreateDefaultContext()
    u = dict(tau=[1.0, -3.0], q0=[0.01, 0.02], q0_dot=[0.1, -0.1], alpha=[0.05, -0.08])
    _fix(s, c, **u)
    _fix(ad, c_ad, **{k: np.array(v, dtype=float) for k, v in u.items()})
    x = s.EvalUniquePeriodicDiscreteUpdate(c).get_vector(0).CopyToVector()
    x_ad = ad.EvalUniquePeriodicDiscreteUpdate(c_ad).get_vector(0).CopyToVector()
    np.testing.assert_allclose([v.value() for v in x_ad], x, rtol=1e-14)
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    c_ad.SetDiscreteState(0, InitializeAutoDiff(np.zeros(4)).flatten())
    grad = ExtractGradient(ad.get_p_BCom_d_output_port().Eval(c_ad))
    l = s.params.l
    np.testing.assert_allclose(grad[:, :2], [[0, l], [-l, 0], [0, 0]], atol=1e-14)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(K_d=(225.0, 600.0), K_s=(2000.0, 600.0)), r"K_d\[y\]"),  # K_d == K_s
        (dict(K_d=(2500.0, 110.0), K_s=(2000.0, 600.0)), r"K_d\[x\]"),  # K_d > K_s
        (dict(B_d=(135.0, -50.0)), r"B_d\[y\]"),
        (dict(B_d=(0.0, 50.0)), r"B_d\[x\]"),
        (dict(K_d=(-1.0, 110.0)), r"K_d\[x\]"),
        (dict(K_s=(2000.0, float("inf"))), r"K_s\[y\]"),
        (dict(m=0.0), r"\.m "),
        (dict(l=-0.5), r"\.l "),
        (dict(T=0.0), r"\.T "),
        (dict(K_d=(1.0, 2.0, 3.0)), r"K_d"),
        (dict(m=None), r"AdmittanceParams\.m "),  # not float()'s TypeError naming nothing
        (dict(l="half a metre"), r"AdmittanceParams\.l "),
    ],
)
def test_bad_parameters_raise_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        AdmittanceParams(**kwargs)


def test_yaml_loading(tmp_path):
    """load_params reads the frozen dataclass with yaml_load_typed; keys left out keep defaults."""
    f = tmp_path / "adm.yaml"
    f.write_text("admittance:\n  K_d: [200.0, 100.0]\n  compliant: false\n  T: 0.002\n")
    p = load_params(AdmittanceParams, filename=f, child_name="admittance")
    assert p == AdmittanceParams(K_d=(200.0, 100.0), compliant=False, T=2e-3)
    assert load_params(AdmittanceParams, data="{}") == AdmittanceParams()
    with pytest.raises(ValueError, match=r"K_d\[y\]"):
        load_params(AdmittanceParams, data="K_d: [200.0, 700.0]")
    with pytest.raises(RuntimeError, match="Kd"):
        load_params(AdmittanceParams, data="Kd: [200.0, 100.0]")


def test_for_variant():
    from slopebal_drake.systems.discrete_admittance import K_S_IDENTIFIED

    for variant, K_s in K_S_IDENTIFIED.items():
        assert AdmittanceParams.for_variant(variant).K_s == K_s
    with pytest.raises(ValueError, match="variant"):
        AdmittanceParams.for_variant("wooden")


def test_yaml_nested_container_of_frozen_params():
    """A mutable dataclass holding frozen parameter dataclasses loads recursively."""
    import dataclasses

    from slopebal_drake.systems import FilterParams

    @dataclasses.dataclass
    class Container:
        admittance: AdmittanceParams = dataclasses.field(default_factory=AdmittanceParams)
        filter: FilterParams = dataclasses.field(default_factory=FilterParams)
        name: str = "x"

    c = load_params(Container, data="admittance: {B_d: [100.0, 40.0]}\nfilter: {cutoff_hz: 4}\n")
    assert c.admittance == AdmittanceParams(B_d=(100.0, 40.0)) and c.filter.cutoff_hz == 4.0
    assert c.name == "x"
    with pytest.raises(ValueError, match=r"B_d\[x\]"):
        load_params(Container, data="admittance: {B_d: [-1.0, 40.0]}\n")

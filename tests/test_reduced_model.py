"""The reduced model of Fig. 3: the pendulum (3) closed by DiscreteAdmittance, against eq. (5).

Expectations are computed here, not taken from the package: the plant step is written out from
(3) with semi-implicit Euler, the ideal response of (4) that eq. (5) is checked against is its
closed form (:func:`_ideal_q`; the package's own continuous simulation of (4) is tested against
it too), and the discrete state space of (3) with (11), (12), (14) is derived below
(:func:`hand_state_space`) by composing the update equations as linear functionals.

Measured (see the xfail reasons): the paper's gains do NOT give a stable loop in this model.
The discrete law (11)-(12) leaves a fast mode near ``sqrt(K_s / (B_d T))`` rad/s which grows at
``(B_d^2 - K_d I) / (2 I B_d)`` 1/s whatever ``T`` (derived and tested below), so it is unstable
whenever the virtual damping ratio ``B_d / (2 sqrt(K_d I))`` exceeds 0.5; the paper's gains
have 0.76 (sagittal) and 1.43 (lateral) with I = 9.84 kg m^2.  The claim of eq. (5)
is therefore tested on a grid inside the stable region, and the paper's gains are xfail.
"""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from scipy.linalg import expm
from scipy.optimize import linear_sum_assignment

from slopebal_drake.analysis.linearization import discrete_linearization
from slopebal_drake.analysis.reduced_model import (
    CompliantPendulum,
    ReducedModelParams,
    SensingDelay,
    TorquePulse,
    VirtualSpringDamper,
    closed_form_state_space,
    fast_mode,
    fast_mode_asymptote,
    linearize_reduced,
    make_reduced_loop,
    simulate_reduced,
    simulate_virtual_spring_damper,
)

RNG_SEED = 20240917
RMS_TOLERANCE = 0.05  # eq. (5) claim: within 5 % RMS of the ideal response
LINEAR_RTOL = 1e-6


# ---- the hand derivation -----------------------------------------------------------------------


def hand_state_space(p: ReducedModelParams, *, delay: int = 0, input_name: str = "tau_in",
                     computation_delay: bool = True, exact_zoh: bool = False,
                     torque_cutoff_hz: float = math.inf):
    """Discrete state space of the loop about upright, composed from the update equations.

    Every quantity is a row vector acting on ``z = [q, q_dot, theta_d(i-1), tau(i-1),
    s_1..s_d, u]`` (``s_j``: measured torque j samples ago; ``u``: the input).

    Args:
        p: the model.
        delay: extra samples of delay on the measured torque.
        input_name: ``"tau_in"``: loop broken at the admittance's torque input (u goes to the
            admittance, output = the measured torque it would see); ``"tau_ext"``: loop
            closed, u = external torque on the pendulum, output = ``[q, q_dot]``.
        computation_delay: True (the package's timing): the command computed from the
            measurement at t_k acts over the next period; False: over the period its
            measurement starts (an ideal controller with no computation time).
        exact_zoh: step (3), linearised, by its exact zero-order-hold map instead of
            semi-implicit Euler.
        torque_cutoff_hz: a first-order low-pass on the torque the admittance reads,
            ``tau_f += beta (tau - tau_f)``, ``beta = 1 - exp(-2 pi f T)``, as a real F/T
            sensor's filter would add; ``tau(i-1)`` is then the filter's state (closed loop,
            ``delay = 0``).  Default: none.

    Returns:
        ``(A, B, C)``.
    """
    n = 4 + delay
    e = np.eye(n + 1)
    q, q_dot, theta_prev, tau_prev, u = e[0], e[1], e[2], e[3], e[n]
    I = p.m * p.l**2 + p.I_c
    mgl = p.m * p.g * p.l
    K_s, K_d, B_d, T = p.K_s, p.K_d, p.B_d, p.T
    # eq. (7): the spring torque on the pendulum at t_k, under the reference held since t_k-1.
    tau_plant = -K_s * (q - theta_prev)
    tau_ext = u if input_name == "tau_ext" else 0 * u
    tau_seen = tau_plant if delay == 0 else e[4 + delay - 1]
    if math.isfinite(torque_cutoff_hz):
        beta = 1.0 - math.exp(-2.0 * math.pi * torque_cutoff_hz * T)
        tau_seen = tau_prev + beta * (tau_seen - tau_prev)
    tau_in = u if input_name == "tau_in" else tau_seen
    # eq. (14) linearised (q0 = q0_dot = alpha = 0), backward difference of tau, (12), (11).
    tau_g = mgl * (theta_prev - tau_in / K_s)
    tau_dot = (tau_in - tau_prev) / T
    A_i = (K_d - K_s) / K_s * tau_in + B_d / K_s * tau_dot - tau_g
    theta_next = T / (K_d * T + B_d) * A_i + B_d / (K_d * T + B_d) * theta_prev
    # eq. (3), sin(q) ~ q: x' = a_d x + b_d w with w = K_s theta_applied + tau_ext.
    applied = theta_prev if computation_delay else theta_next
    w = K_s * applied + tau_ext
    if exact_zoh:
        a_c = np.array([[0.0, 1.0], [(mgl - K_s) / I, 0.0]])
        m = expm(np.block([[a_c, np.array([[0.0], [1.0 / I]])], [np.zeros((1, 3))]]) * T)
        a_d, b_d = m[:2, :2], m[:2, 2]
        q_next = a_d[0, 0] * q + a_d[0, 1] * q_dot + b_d[0] * w
        q_dot_next = a_d[1, 0] * q + a_d[1, 1] * q_dot + b_d[1] * w
    else:  # semi-implicit Euler
        q_ddot = (mgl * q - K_s * q + w) / I
        q_dot_next = q_dot + T * q_ddot
        q_next = q + T * q_dot_next
    rows = [q_next, q_dot_next, theta_next, tau_in]
    if delay:
        rows.append(tau_plant)
        rows += [e[4 + j - 1] for j in range(1, delay)]
    M = np.array(rows)
    if input_name == "tau_in":
        C = tau_seen[None, :n]
    else:
        C = np.array([q[:n], q_dot[:n]])
    return M[:, :n], M[:, n:], C


def _assert_eigenvalues_close(a, b, rtol):
    cost = np.abs(a[:, None] - b[None, :])
    rows, cols = linear_sum_assignment(cost)
    err = np.abs(a[rows] - b[cols]) / np.maximum(np.abs(b[cols]), 1e-12)
    assert err.max() < rtol, f"eigenvalues differ by {err.max():.3g} relative"


def _stable_params(**changes):
    """Sagittal defaults at damping ratio 0.3 (B_d = 0.6 sqrt(K_d I)): in the stable region."""
    p = ReducedModelParams()
    return p.replace(**{"B_d": 0.6 * math.sqrt(p.K_d * p.I), **changes})


# ---- blocks ------------------------------------------------------------------------------------


def test_blocks_convert_to_autodiff():
    """All three new blocks, and the closed-loop diagram, are scalar-convertible."""
    p = ReducedModelParams()
    for system in (CompliantPendulum(p), SensingDelay(p.T, 3, 1), VirtualSpringDamper(p)):
        assert system.ToAutoDiffXdMaybe() is not None
    assert make_reduced_loop(p, sensing_delay_periods=2).diagram.ToAutoDiffXdMaybe() is not None


def test_pendulum_ports_and_feedthrough():
    """The plant's ports have the documented sizes; only theta_d -> tau is feedthrough."""
    plant = CompliantPendulum(ReducedModelParams())
    sizes = {plant.get_input_port(i).get_name(): plant.get_input_port(i).size()
             for i in range(plant.num_input_ports())}
    assert sizes == {"theta_d": 1, "tau_ext": 1, "alpha": 1}
    assert plant.get_state_output_port().size() == 2
    assert plant.get_tau_output_port().size() == 1
    tau_out = plant.get_tau_output_port().get_index()
    assert plant.HasDirectFeedthrough(plant.get_theta_d_input_port().get_index(), tau_out)
    assert not plant.HasDirectFeedthrough(plant.get_tau_ext_input_port().get_index(), tau_out)
    assert not plant.HasDirectFeedthrough(
        plant.get_theta_d_input_port().get_index(), plant.get_state_output_port().get_index()
    )


def test_pendulum_step_is_semi_implicit_euler_of_eq3():
    """One update = semi-implicit Euler of I q'' = tau_ext + m g l sin(q+alpha) + K_s(theta_d-q)."""
    rng = np.random.default_rng(RNG_SEED)
    p = ReducedModelParams(
        m=rng.uniform(20, 40), l=rng.uniform(0.4, 0.7), K_s=rng.uniform(300, 3000)
    )
    plant = CompliantPendulum(p)
    context = plant.CreateDefaultContext()
    for _ in range(5):
        q, q_dot, theta_d, tau_ext, alpha = rng.uniform(-0.3, 0.3, size=5) * [1, 5, 1, 50, 1]
        plant.set_state(context, q, q_dot)
        plant.get_theta_d_input_port().FixValue(context, [theta_d])
        plant.get_tau_ext_input_port().FixValue(context, [tau_ext])
        plant.get_alpha_input_port().FixValue(context, [alpha])
        I = p.m * p.l**2 + p.I_c
        q_ddot = (tau_ext + p.m * p.g * p.l * math.sin(q + alpha) + p.K_s * (theta_d - q)) / I
        q_dot_next = q_dot + p.T * q_ddot
        expected = [q + p.T * q_dot_next, q_dot_next]
        got = plant.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).CopyToVector()
        np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-15)


def test_measured_torque_is_the_base_torque_on_the_pendulum():
    """tau = -K_s (q - theta_d): COM ahead of the reference (q > theta_d) gives tau < 0 (eq. 7)."""
    p = ReducedModelParams()
    plant = CompliantPendulum(p)
    context = plant.CreateDefaultContext()
    plant.set_state(context, 0.02, 0.0)
    plant.get_theta_d_input_port().FixValue(context, [0.005])
    tau = plant.get_tau_output_port().Eval(context)[0]
    assert tau == pytest.approx(-p.K_s * (0.02 - 0.005), rel=1e-14)
    assert tau < 0


def test_sensing_delay_adds_exactly_d_samples():
    """SensingDelay(T, 3) read by a discrete block at tick k gives its input at tick k - 3."""
    p = ReducedModelParams()
    delay = SensingDelay(p.T, 3, 1)
    context = delay.CreateDefaultContext()
    outputs = []
    for k in range(8):
        outputs.append(delay.get_output_port().Eval(context)[0])
        delay.get_input_port().FixValue(context, [float(k + 1)])
        context.SetDiscreteState(delay.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0)
                                 .CopyToVector())
    assert outputs == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]


# ---- eq. (5): the closed loop replicates the virtual system ------------------------------------


def _ideal_q(p, t, *, impulse=0.0, pulses=()):
    """q(t) of the ideal system (4), ``I q'' + B_d q' + K_d q = tau_ext`` (q_0 = 0, at rest at
    t = 0 but for the impulse), in closed form: with ``x = [q, q']``, ``A = [[0, 1], [-K_d/I,
    -B_d/I]]`` and ``b = [0, 1/I]``, an impulse ``H`` gives ``x(t) = e^{At} [0, H/I]`` and a
    torque step ``u`` from ``t_s`` gives ``x(t) = u A^{-1} (e^{A(t - t_s)} - 1) b``; a pulse is
    a step up and a step down."""
    A = np.array([[0.0, 1.0], [-p.K_d / p.I, -p.B_d / p.I]])
    b = np.array([0.0, 1.0 / p.I])
    A_inv = np.linalg.inv(A)

    def step(s):  # response to a unit torque applied from s = 0
        return np.array([(A_inv @ (expm(A * si) - np.eye(2)) @ b)[0] if si > 0 else 0.0
                         for si in s])

    q = np.array([(expm(A * tk) @ [0.0, impulse / p.I])[0] for tk in t])
    for pulse in pulses:
        q += pulse.torque * (step(t - pulse.t_start) - step(t - pulse.t_start - pulse.duration))
    return q


_H = 1.0  # impulse [N m s]
_PULSE = (TorquePulse(t_start=0.1, duration=0.1, torque=20.0),)
_DISTURBANCES = (("impulse", dict(impulse=_H)), ("pulse", dict(pulses=_PULSE)))


def _rms_errors(p, t_final=3.0):
    """Relative RMS error of q vs the ideal (4) in closed form, for an impulse and a pulse."""
    errors = {}
    for name, kw in _DISTURBANCES:
        real = simulate_reduced(p, t_final, **kw)
        assert real["t"] == pytest.approx(np.arange(real["t"].size) * p.T, abs=1e-12)
        ref = _ideal_q(p, real["t"], **kw)
        e = real["q"] - ref
        errors[name] = float(np.sqrt(np.mean(e**2)) / np.sqrt(np.mean(ref**2)))
    return errors


@pytest.mark.parametrize("zeta", [0.3, 1.43])
def test_ideal_system_simulation_matches_its_closed_form(zeta):
    """The package's ideal (4), simulated on its own (error-controlled), is the closed form's
    q(k T) within 1e-6 RMS relative, under- and overdamped."""
    p = ReducedModelParams()
    p = p.replace(K_d=0.34 * p.K_s, B_d=zeta * 2 * math.sqrt(0.34 * p.K_s * p.I))
    for _, kw in _DISTURBANCES:
        ideal = simulate_virtual_spring_damper(p, 3.0, **kw)
        ref = _ideal_q(p, ideal["t"], **kw)
        rms = np.sqrt(np.mean((ideal["q"] - ref) ** 2)) / np.sqrt(np.mean(ref**2))
        assert rms < 1e-6, (kw, rms)


GRID_K_D_OVER_K_S = (0.075, 0.34, 0.9)  # K_d / K_s < 1 (sagittal default K_s)
GRID_ZETA = (0.2, 0.45)  # virtual damping ratios inside the stable region (< 0.5)


@pytest.mark.parametrize("K_d_over_K_s", GRID_K_D_OVER_K_S)
@pytest.mark.parametrize("zeta", GRID_ZETA)
def test_closed_loop_replicates_virtual_spring_damper_on_grid(K_d_over_K_s, zeta):
    """eq. (5): q of pendulum + admittance within 5 % RMS of the ideal (4), pulse and impulse."""
    p = ReducedModelParams()
    K_d = K_d_over_K_s * p.K_s
    p = p.replace(K_d=K_d, B_d=zeta * 2 * math.sqrt(K_d * p.I))
    errors = _rms_errors(p)
    assert max(errors.values()) < RMS_TOLERANCE, errors


@pytest.mark.xfail(
    strict=True,
    reason=(
        "measured: the paper's gains give an unstable loop in this model, max|z| = 1.00145 "
        "(sagittal, zeta 0.76) and 1.00601 (lateral, zeta 1.43); relative RMS error of q vs (4) "
        "over 3 s: sagittal 0.128 (impulse) / 0.009 (pulse), lateral 3.4e4 / 4.5e2 (diverged)"
    ),
)
@pytest.mark.parametrize("axis", ["y", "x"])
def test_paper_gains_replicate_virtual_spring_damper(axis):
    """eq. (5) at the paper's gains (110/50 sagittal, 225/135 lateral): within 5 % RMS."""
    errors = _rms_errors(ReducedModelParams.paper(axis))
    assert max(errors.values()) < RMS_TOLERANCE, errors


@pytest.mark.xfail(
    strict=True,
    reason=(
        "measured at zeta 0.3 (stable): after an impulse the virtual energy rises by 1.1e-5 E0 "
        "in the first period (the admittance acts one period late), by up to 4.1e-4 E0 in one "
        "step and 2.8e-3 E0 above its running minimum later (the lightly damped ~180 rad/s mode "
        "of the discrete law); (4) integrated by the same semi-implicit Euler never increases"
    ),
)
def test_virtual_energy_never_increases_after_disturbance():
    """Passivity: with no input after an impulse, 0.5 I q_dot^2 + 0.5 K_d q^2 never increases."""
    p = _stable_params()
    log = simulate_reduced(p, 3.0, impulse=1.0)
    I = p.m * p.l**2 + p.I_c
    E = 0.5 * I * log["q_dot"] ** 2 + 0.5 * p.K_d * log["q"] ** 2
    assert np.diff(E).max() <= 1e-9 * E[0]


def test_virtual_energy_is_dissipated_where_stable():
    """After an impulse (stable gains) the virtual energy falls below 1 % of its start in 3 s.

    The weaker, dissipative half of the passivity claim (the strict one is xfail above).
    """
    p = _stable_params()
    log = simulate_reduced(p, 3.0, impulse=1.0)
    I = p.m * p.l**2 + p.I_c
    E = 0.5 * I * log["q_dot"] ** 2 + 0.5 * p.K_d * log["q"] ** 2
    assert E[-1] < 0.01 * E[0]
    assert E.max() < 1.01 * E[0]



# ---- are the two failures above the law's, or this model's timing? ------------------------------


@pytest.mark.parametrize("exact_zoh", [False, True])
@pytest.mark.parametrize("computation_delay", [True, False])
@pytest.mark.parametrize("axis", ["y", "x"])
def test_paper_gains_are_unstable_whatever_the_timing(axis, computation_delay, exact_zoh):
    """The paper's gains are unstable with or without the period of computation delay, and with
    the pendulum stepped exactly: the instability is the law's (11)-(12), not this model's
    timing or integrator (sagittal 1.00141-1.00145, lateral 1.00505-1.00604)."""
    A, _, _ = hand_state_space(ReducedModelParams.paper(axis), input_name="tau_ext",
                               computation_delay=computation_delay, exact_zoh=exact_zoh)
    assert max(abs(np.linalg.eigvals(A))) > 1.001


@pytest.mark.parametrize("cutoff_hz", [500.0, 100.0, 30.0, 10.0, 2.0])
def test_paper_lateral_gains_stay_unstable_with_a_filtered_torque(cutoff_hz):
    """A first-order low-pass on the measured torque does not rescue the paper's lateral gains
    at any cutoff from 500 to 2 Hz (max|z| 1.00598 to 1.00259); the sagittal ones become barely
    stable below about 10 Hz (0.99995), which the paper does not mention either."""
    A, _, _ = hand_state_space(ReducedModelParams.paper("x"), input_name="tau_ext",
                               torque_cutoff_hz=cutoff_hz)
    assert max(abs(np.linalg.eigvals(A))) > 1.002


def test_virtual_energy_rises_without_the_computation_delay_too():
    """Without the period of computation delay the virtual energy after an impulse still rises
    by more than 1e-4 E0 in one step (4.15e-4; 4.11e-4 with it): the strict-passivity xfail is
    the discrete law's, not the delay's.  Integrated on the linear map, at damping ratio 0.3."""
    p = _stable_params()
    I = p.m * p.l**2 + p.I_c
    A, _, _ = hand_state_space(p, input_name="tau_ext", computation_delay=False)
    assert max(abs(np.linalg.eigvals(A))) < 1.0
    x, E = np.array([0.0, 1.0 / I, 0.0, 0.0]), []  # a 1 N m s impulse
    for _ in range(3000):
        E.append(0.5 * I * x[1] ** 2 + 0.5 * p.K_d * x[0] ** 2)
        x = A @ x
    assert np.diff(E).max() > 1e-4 * E[0]


# ---- the fast mode, in closed form --------------------------------------------------------------
# Derived here again (fast_mode_asymptote's docstring has the steps): with the measured torque
# tau(i) = r K_s (theta(i-1) - q), r = K_s_plant / K_s, the law (11)-(12) is a second-order
# difference equation in theta_d whose two roots multiply to r B_d / (B_d + T K_d), oscillating
# at sqrt(K_s_plant / (B_d T)); the pendulum's velocity, fed back through B_d, adds r B_d / (2 I).


def _expected_fast_growth_rate(p):
    """sigma = ln(r) / (2 T) + r B_d / (2 I) - K_d / (2 B_d) [1/s], and the scale of its terms."""
    I, r = p.m * p.l**2 + p.I_c, p.K_s_true / p.K_s
    terms = (math.log(r) / (2 * p.T), r * p.B_d / (2 * I), -p.K_d / (2 * p.B_d))
    return sum(terms), sum(abs(t) for t in terms)


def _fastest_mode(A, T):
    """The eigenvalue of the largest frequency, as s = ln(z) / T [1/s]."""
    s = np.log(np.linalg.eigvals(A).astype(complex)) / T
    return s[np.argmax(np.abs(s.imag))]


@pytest.mark.parametrize("axis", ["x", "y"])
def test_too_little_damping_aliases_the_fast_pair_below_minus_one(axis):
    """The first-order growth rate misses a limit of a finite T: the theta_d pair's
    characteristic polynomial (B_d + T K_d) z^2 - (2 B_d - T K_s) z + B_d (the pendulum's
    coupling left out) has a root at z = -1 when B_d = T (K_s - K_d) / 4.  Below about that
    the loop is unstable through a real eigenvalue under -1 although sigma < 0; above it,
    stable (lateral boundary 4.34 N m s/rad at 1 ms, 4.40 by the estimate)."""
    p0 = ReducedModelParams.paper(axis)
    b_alias = p0.T * (p0.K_s - p0.K_d) / 4.0
    low = p0.replace(B_d=0.5 * b_alias)
    assert _expected_fast_growth_rate(low)[0] < 0.0
    A, _, _ = hand_state_space(low, input_name="tau_ext")
    z = np.linalg.eigvals(A)
    worst = z[np.argmax(np.abs(z))]
    assert abs(worst) > 1.0 and abs(worst.imag) < 1e-9 and worst.real < -1.0, worst
    A, _, _ = hand_state_space(p0.replace(B_d=1.1 * b_alias), input_name="tau_ext")
    assert np.abs(np.linalg.eigvals(A)).max() < 1.0


def _random_gains(rng, n):
    p0 = ReducedModelParams()
    for _ in range(n):
        p = p0.replace(m=rng.uniform(10, 60), l=rng.uniform(0.3, 1.0), I_c=rng.uniform(0.2, 3.0),
                       K_d=rng.uniform(50, 500))
        p = p.replace(K_s=rng.uniform(1.5, 30) * max(p.K_d, p.mgl),
                      B_d=rng.uniform(0.2, 2.0) * 2 * math.sqrt(p.K_d * p.I))
        yield p


@pytest.mark.parametrize(("computation_delay", "exact_zoh"),
                         [(True, False), (False, False), (True, True), (False, True)])
def test_fast_mode_growth_rate_is_the_derived_one_on_random_gains(computation_delay, exact_zoh):
    """At T = 10 us the hand state space's fastest mode grows at (B_d^2 - K_d I) / (2 I B_d) and
    oscillates at sqrt(K_s / (B_d T)), within 1 %, for 12 random pendulums and gains, in every
    timing variant: the zeta = 1/2 boundary is this formula's sign."""
    rng = np.random.default_rng(RNG_SEED)
    for p in _random_gains(rng, 12):
        p = p.replace(T=1e-5)
        A, _, _ = hand_state_space(p, input_name="tau_ext", computation_delay=computation_delay,
                                   exact_zoh=exact_zoh)
        s = _fastest_mode(A, p.T)
        sigma, scale = _expected_fast_growth_rate(p)
        assert abs(s.real - sigma) < 0.01 * scale, (p, s, sigma)
        assert abs(s.imag) == pytest.approx(math.sqrt(p.K_s / (p.B_d * p.T)), rel=0.01)


@pytest.mark.parametrize("axis", ["y", "x"])
def test_a_faster_loop_does_not_rescue_the_paper_gains(axis):
    """Drake's linearisation of the reduced diagram at T = 1 ms, 0.1 ms and 10 us: the paper's
    gains stay unstable, the fast mode growing at the same rate (1.44 / 6.03 1/s sagittal /
    lateral, B_d / (2 I) - K_d / (2 B_d) within 1 %); only its frequency rises as 1/sqrt(T)."""
    for T in (1e-3, 1e-4, 1e-5):
        p = ReducedModelParams.paper(axis, T=T)
        lin = linearize_reduced(p, open_loop=False)
        s = _fastest_mode(lin.A(), T)
        sigma, _ = _expected_fast_growth_rate(p)
        assert max(abs(np.linalg.eigvals(lin.A()))) > 1.0
        assert s.real == pytest.approx(sigma, rel=0.01), (T, s)


def test_a_faster_loop_amplifies_a_stiffness_mismatch():
    """With the plant 0.1 % stiffer than the controller's K_s, damping ratio 0.3 is stable at
    T = 1 ms and unstable at 0.1 ms: the mismatch adds ln(r) / (2 T) to the growth rate (the
    package's closed form with K_s_plant, against the formula within 1 % of its terms)."""
    p = _stable_params()
    growth = {}
    for T in (1e-3, 1e-4):
        for r in (0.999, 1.001, 1.0035):
            q = p.replace(T=T, K_s_plant=r * p.K_s)
            A, _, _, _, _ = closed_form_state_space(q, open_loop=False)
            s = _fastest_mode(A, T)
            sigma, scale = _expected_fast_growth_rate(q)
            assert abs(s.real - sigma) < 0.01 * scale, (T, r, s, sigma)
            growth[T, r] = max(abs(np.linalg.eigvals(A)))
    assert growth[1e-3, 1.001] < 1.0 < growth[1e-4, 1.001]


def test_package_fast_mode_matches_the_hand_eigenvalues_and_formula():
    """``fast_mode`` (what ``margins.json`` reports) is the hand state space's fastest mode, and
    ``fast_mode_asymptote`` is the formula derived above, for the paper's gains per axis."""
    for axis in ("y", "x"):
        p = ReducedModelParams.paper(axis)
        A, _, _ = hand_state_space(p, input_name="tau_ext")
        s = _fastest_mode(A, p.T)
        mode = fast_mode(p)
        assert mode.growth_rate_per_s == pytest.approx(s.real, rel=1e-6)
        assert mode.frequency_rad_s == pytest.approx(abs(s.imag), rel=1e-9)
        assert mode.max_abs_eig == pytest.approx(max(abs(np.linalg.eigvals(A))), rel=1e-12)
        pred = fast_mode_asymptote(p.replace(K_s_plant=1.002 * p.K_s))
        assert pred.growth_rate_per_s == pytest.approx(
            _expected_fast_growth_rate(p.replace(K_s_plant=1.002 * p.K_s))[0], rel=1e-12)
    with pytest.raises(ValueError, match="B_d > 0"):
        fast_mode_asymptote(ReducedModelParams(B_d=0.0))


def test_gravity_compensated_on_a_slope():
    """On a 5 deg slope with q0 = -alpha, the upright pose (q = -alpha, tau = 0) stays put."""
    alpha = math.radians(5.0)
    log = simulate_reduced(_stable_params(), 1.0, q_init=-alpha, alpha=alpha)
    np.testing.assert_allclose(log["q"], -alpha, atol=1e-12)
    np.testing.assert_allclose(log["tau"], 0.0, atol=1e-9)


def test_gravity_compensated_after_push_on_a_slope():
    """On a 5 deg slope, after a pulse the pendulum returns to the upright q = -alpha."""
    alpha = math.radians(5.0)
    p = _stable_params()
    log = simulate_reduced(p, 4.0, q_init=-alpha, alpha=alpha,
                           pulses=[TorquePulse(0.1, 0.1, 20.0)])
    deviation = np.abs(log["q"] + alpha)
    assert deviation.max() > 0.01
    assert deviation[-1] < 0.01 * deviation.max()


# ---- linearisation -----------------------------------------------------------------------------


def test_closed_loop_diagram_is_not_a_difference_equation_system():
    """Two stateful blocks: Drake's Linearize is refused with ValueError (never SystemExit)."""
    loop = make_reduced_loop(ReducedModelParams())
    assert loop.diagram.IsDifferenceEquationSystem()[0] is False
    context = loop.diagram.CreateDefaultContext()
    for name in ("tau_ext", "q0", "q0_dot", "alpha"):
        loop.diagram.GetInputPort(name).FixValue(context, [0.0])
    with pytest.raises(ValueError, match="difference-equation"):
        discrete_linearization(loop.diagram, context, method="drake")


@pytest.mark.parametrize("method", ["autodiff", "simulator_fd", "blockwise"])
@pytest.mark.parametrize("delay", [0, 2])
@pytest.mark.parametrize("input_name", ["tau_in", "tau_ext"])
def test_drake_linearisation_matches_hand_derivation(method, delay, input_name):
    """A, B, C of the Drake diagram equal the hand-derived state space within 1e-6 relative."""
    p = ReducedModelParams()
    lin = linearize_reduced(p, sensing_delay_periods=delay, open_loop=input_name == "tau_in",
                            method=method)
    A, B, C = hand_state_space(p, delay=delay, input_name=input_name)
    assert lin.time_period() == p.T
    for got, expected in ((lin.A(), A), (lin.B(), B), (lin.C(), C)):
        assert got.shape == expected.shape
        scale = max(np.abs(expected).max(), 1e-300)
        assert np.abs(got - expected).max() <= LINEAR_RTOL * scale


@pytest.mark.parametrize("axis", ["y", "x"])
def test_closed_loop_eigenvalues_match_hand_derivation(axis):
    """Closed-loop eigenvalues (Drake, paper gains per axis) equal the hand ones within 1e-6."""
    p = ReducedModelParams.paper(axis)
    lin = linearize_reduced(p, open_loop=False)
    A, _, _ = hand_state_space(p, input_name="tau_ext")
    _assert_eigenvalues_close(np.linalg.eigvals(lin.A()), np.linalg.eigvals(A), LINEAR_RTOL)


def test_package_closed_form_matches_hand_derivation():
    """closed_form_state_space (used by the stability maps) equals the hand one, incl. K_d > K_s."""
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(5):
        p = ReducedModelParams(K_d=rng.uniform(10, 1200), B_d=rng.uniform(-20, 200),
                               K_s=rng.uniform(300, 3000), I_c=rng.uniform(0, 3))
        d = int(rng.integers(0, 4))
        A, B, C, _, T = closed_form_state_space(p, sensing_delay_periods=d, open_loop=True)
        Ah, Bh, Ch = hand_state_space(p, delay=d)
        np.testing.assert_allclose(A, Ah, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(B, Bh, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(C, Ch, rtol=1e-12, atol=1e-15)


def test_simulation_follows_the_linear_map():
    """A small impulse: the Simulator's q equals the hand-derived linear recursion (event order)."""
    p = _stable_params()
    H = 0.05  # [N m s]
    log = simulate_reduced(p, 1.0, impulse=H)
    A, _, _ = hand_state_space(p, input_name="tau_ext")
    I = p.m * p.l**2 + p.I_c
    x = np.array([0.0, H / I, 0.0, 0.0])
    q = []
    for _ in log["t"]:
        q.append(x[0])
        x = A @ x
    np.testing.assert_allclose(log["q"], q, rtol=0, atol=1e-6 * np.abs(q).max())


def test_reduced_loop_exports_documented_ports():
    """Closed and open builds export the documented ports; the open one adds tau_in."""
    for open_loop, extra in ((False, set()), (True, {"tau_in"})):
        d = make_reduced_loop(ReducedModelParams(), open_loop=open_loop).diagram
        inputs = {d.get_input_port(i).get_name() for i in range(d.num_input_ports())}
        outputs = {d.get_output_port(i).get_name() for i in range(d.num_output_ports())}
        assert inputs == {"tau_ext", "q0", "q0_dot", "alpha"} | extra
        assert outputs == {"state", "theta_d", "tau"}


def test_unused_axis_stays_at_rest():
    """The admittance channel without a pendulum keeps theta_d = tau(i-1) = 0 during a push."""
    p = _stable_params()
    loop = make_reduced_loop(p)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.diagram.GetInputPort("tau_ext").FixValue(context, [20.0])
    for name in ("q0", "q0_dot", "alpha"):
        loop.diagram.GetInputPort(name).FixValue(context, [0.0])
    simulator.AdvanceTo(0.2)
    x = loop.admittance.GetMyContextFromRoot(context).get_discrete_state(0).CopyToVector()
    used, unused = p.axis_index, 1 - p.axis_index
    assert abs(x[used]) > 1e-3  # theta_d of the used channel moved
    assert x[unused] == 0.0 and x[2 + unused] == 0.0

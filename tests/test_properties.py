"""Property-based tests (hypothesis) of the paper's blocks (issue 8).

- LogicTerrainEstimator: while the COP is outside the firm region, ``alpha_est`` never changes,
  whatever the IMU and joint angles do (eq. 20); nor does it on invalid inputs.
- InclinationFilter: for inputs bounded in ``[lo, hi]`` (and a start inside it) the output
  stays in ``[lo, hi]`` (each step is a convex combination, the pole is in (0, 1)).
- DiscreteAdmittance: at a fixed gravity torque, the one-step map is linear in
  ``(theta_d(i-1), tau(i-1), tau, q0, q0_dot)``: checked (a) with a negligible pendulum mass,
  where it is linear, superposition and scaling; (b) at the real mass with the argument of the
  gravity torque (14) held fixed by the choice of ``alpha``, where it is affine: the map of an
  affine combination of inputs is that combination of the maps.
- AttitudeCompensator: ``R_body`` is a proper rotation (unit quaternion, ``w >= 0``,
  orthonormal, det +1) and keeps the waist upright: ``R_WB R_body`` has a vertical z axis when
  the base is tilted about a horizontal axis by ``alpha`` (tilt model ``paper``), and is the
  identity on the roll-pitch board (tilt model ``roll_pitch``).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix

from slopebal_drake.robot.model import make_controller_plant, nominal_posture_vector
from slopebal_drake.systems import (
    AdmittanceParams,
    AttitudeCompensator,
    CompensatorParams,
    DiscreteAdmittance,
    EstimatorParams,
    FilterParams,
    InclinationFilter,
    LogicTerrainEstimator,
)

PROPERTY = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

_finite = dict(allow_nan=False, allow_infinity=False)


def _step(system, context):
    xd = system.EvalUniquePeriodicDiscreteUpdate(context)
    for g in range(xd.num_groups()):
        context.SetDiscreteState(g, xd.get_vector(g).CopyToVector())


# ---- estimator --------------------------------------------------------------------------------
_KIN_PLANT = None
# The paper's firm-contact region (Sec. II-B, eq. 21; bounds inclusive) [m], typed here rather
# than read from EstimatorParams.in_region, which the gate itself uses.
_REGION_X, _REGION_Y = (-0.03, 0.10), (-0.095, 0.095)


def _estimator(fault_monitor=False):
    global _KIN_PLANT
    if _KIN_PLANT is None:
        _KIN_PLANT = make_controller_plant()[0]
    return LogicTerrainEstimator(_KIN_PLANT, EstimatorParams(fault_monitor=fault_monitor))


def _outside_cop():
    point = st.tuples(st.floats(-0.3, 0.3, **_finite), st.floats(-0.3, 0.3, **_finite))
    return point.filter(lambda p: not (_REGION_X[0] <= p[0] <= _REGION_X[1]
                                       and _REGION_Y[0] <= p[1] <= _REGION_Y[1]))


_pose = st.tuples(
    st.lists(st.floats(-0.4, 0.4, **_finite), min_size=3, max_size=3),  # IMU roll-pitch-yaw
    st.lists(st.floats(-0.1, 0.1, **_finite), min_size=23, max_size=23),  # joint offsets
)


@PROPERTY
@given(
    alpha0=st.tuples(st.floats(-0.5, 0.5, **_finite), st.floats(-0.5, 0.5, **_finite)),
    steps=st.lists(st.tuples(_pose, _outside_cop()), min_size=1, max_size=8),
)
def test_estimate_never_changes_while_cop_is_outside_the_region(alpha0, steps):
    s = _estimator()
    c = s.CreateDefaultContext()
    s.set_initial_state(c, alpha_est=alpha0)
    q_nom = nominal_posture_vector()
    for (rpy, dq), cop in steps:
        imu = RotationMatrix(RollPitchYaw(rpy)).ToQuaternion().wxyz()
        s.get_imu_orientation_input_port().FixValue(c, imu)
        s.get_q_input_port().FixValue(c, q_nom + np.array(dq))
        s.get_p_cop_input_port().FixValue(c, np.array(cop))
        _step(s, c)
        np.testing.assert_array_equal(s.get_alpha_est_output_port().Eval(c), alpha0)
        assert s.get_gate_output_port().Eval(c)[0] == 0.0


_bad = st.sampled_from([math.nan, math.inf, -math.inf])


@PROPERTY
@given(
    alpha0=st.tuples(st.floats(-0.5, 0.5, **_finite), st.floats(-0.5, 0.5, **_finite)),
    port=st.sampled_from(["imu_orientation", "q", "p_cop"]),
    index=st.integers(0, 22),
    bad=_bad,
)
def test_estimate_never_changes_on_a_non_finite_input(alpha0, port, index, bad):
    s = _estimator(fault_monitor=True)
    c = s.CreateDefaultContext()
    s.set_initial_state(c, alpha_est=alpha0, alpha_foot=alpha0)
    inputs = {"imu_orientation": np.array([1.0, 0, 0, 0]), "q": nominal_posture_vector(),
              "p_cop": np.zeros(2)}
    inputs[port] = inputs[port].copy()
    inputs[port][index % inputs[port].size] = bad
    for name, value in inputs.items():
        s.GetInputPort(name).FixValue(c, value)
    _step(s, c)
    np.testing.assert_array_equal(s.get_alpha_est_output_port().Eval(c), alpha0)
    np.testing.assert_array_equal(s.get_alpha_foot_output_port().Eval(c), alpha0)
    assert s.GetOutputPort("fault").Eval(c)[0] == 1.0


# ---- filter ------------------------------------------------------------------------------------
@st.composite
def _bounded_sequence(draw):
    lo = draw(st.floats(-1.0, 1.0, **_finite))
    hi = lo + draw(st.floats(0.0, 1.0, **_finite))
    n = draw(st.integers(1, 60))
    u = draw(st.lists(st.tuples(st.floats(lo, hi, **_finite), st.floats(lo, hi, **_finite)),
                      min_size=n, max_size=n))
    y0 = draw(st.tuples(st.floats(lo, hi, **_finite), st.floats(lo, hi, **_finite)))
    return lo, hi, np.array(u), np.array(y0)


@PROPERTY
@given(data=_bounded_sequence(), T=st.sampled_from([1e-3, 2e-3, 5e-3]),
       cutoff_fraction=st.floats(0.001, 0.99, **_finite))
def test_filter_output_stays_within_the_input_range(data, T, cutoff_fraction):
    lo, hi, u, y0 = data
    s = InclinationFilter(FilterParams(cutoff_hz=cutoff_fraction * 0.5 / T, T=T))
    c = s.CreateDefaultContext()
    s.set_initial_state(c, y0)
    tol = 1e-12 * max(1.0, abs(lo), abs(hi))
    for u_n in u:
        s.get_alpha_est_input_port().FixValue(c, u_n)
        _step(s, c)
        y = s.get_alpha_filter_output_port().Eval(c)
        assert np.all(y >= lo - tol) and np.all(y <= hi + tol), (y, lo, hi)


# ---- admittance ----------------------------------------------------------------------------------
def _vec(lo, hi):
    return st.tuples(st.floats(lo, hi, **_finite), st.floats(lo, hi, **_finite))


_admittance_input = st.fixed_dictionaries({
    "theta_prev": _vec(-0.2, 0.2), "tau_prev": _vec(-30.0, 30.0), "tau": _vec(-30.0, 30.0),
    "q0": _vec(-0.3, 0.3), "q0_dot": _vec(-1.0, 1.0),
})


def _admittance_step(s, x, alpha):
    c = s.CreateDefaultContext()
    s.set_initial_state(c, theta_d=x["theta_prev"], tau=x["tau_prev"])
    for name in ("tau", "q0", "q0_dot"):
        s.GetInputPort(name).FixValue(c, np.array(x[name]))
    s.get_alpha_input_port().FixValue(c, np.asarray(alpha))
    return s.EvalUniquePeriodicDiscreteUpdate(c).get_vector(0).CopyToVector()  # [theta, tau]


def _combine(a, x1, b, x2):
    return {k: tuple(a * np.array(x1[k]) + b * np.array(x2[k])) for k in x1}


_gains = st.fixed_dictionaries({
    "K_d": _vec(50.0, 500.0), "B_d": _vec(10.0, 200.0), "compliant": st.booleans(),
})


@PROPERTY
@given(gains=_gains, x1=_admittance_input, x2=_admittance_input,
       c=st.floats(-3.0, 3.0, **_finite))
def test_admittance_is_linear_without_gravity_torque(gains, x1, x2, c):
    """m -> 0 (1e-12 kg): tau_g vanishes and the map is linear (alpha only enters tau_g)."""
    s = DiscreteAdmittance(AdmittanceParams(**gains, m=1e-12))
    f1, f2 = _admittance_step(s, x1, [0.1, -0.2]), _admittance_step(s, x2, [0.3, 0.0])
    f12 = _admittance_step(s, _combine(1.0, x1, 1.0, x2), [-0.2, 0.1])
    _assert_same_step(f12, f1 + f2)
    _assert_same_step(_admittance_step(s, _combine(c, x1, 0.0, x2), [0.0, 0.0]), c * f1)


def _assert_same_step(got, expected):
    """theta_d to 1e-10 rad (the gravity torque's nonlinearity at the real mass shows at
    1e-6 rad per step here), tau(i) to rounding."""
    np.testing.assert_allclose(got[0:2], expected[0:2], rtol=0,
                               atol=1e-10 * (1.0 + np.abs(expected[0:2]).max()))
    np.testing.assert_allclose(got[2:4], expected[2:4], rtol=1e-12, atol=1e-12)


@PROPERTY
@given(gains=_gains, x1=_admittance_input, x2=_admittance_input,
       a=st.floats(-2.0, 3.0, **_finite), arg=_vec(-0.3, 0.3))
def test_admittance_is_affine_at_fixed_gravity_torque(gains, x1, x2, a, arg):
    """The real pendulum, with alpha chosen so that the argument of sin in (14) is ``arg``:
    tau_g = m g l sin(arg) is the same for every input, and the map is affine."""
    s = DiscreteAdmittance(AdmittanceParams(**gains))
    K_s = np.array(s.params.K_s)

    def alpha_for(x):  # theta_d(i-1) - tau/K_s + alpha = arg (compliant); without tau (stiff)
        tau_term = np.array(x["tau"]) / K_s if s.params.compliant else 0.0
        return np.array(arg) - np.array(x["theta_prev"]) + tau_term

    x3 = _combine(a, x1, 1.0 - a, x2)
    f1, f2 = _admittance_step(s, x1, alpha_for(x1)), _admittance_step(s, x2, alpha_for(x2))
    f3 = _admittance_step(s, x3, alpha_for(x3))
    _assert_same_step(f3, a * f1 + (1.0 - a) * f2)


# ---- compensator ---------------------------------------------------------------------------------
def _assert_proper_rotation(wxyz):
    wxyz = np.asarray(wxyz)
    assert abs(np.linalg.norm(wxyz) - 1.0) < 1e-12 and wxyz[0] >= 0.0
    R = RotationMatrix(Quaternion(wxyz)).matrix()
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert abs(np.linalg.det(R) - 1.0) < 1e-12
    return R


def _swing(alpha):
    """R_WB of a base tilted about a horizontal axis so that its normal k_b gives ``alpha``
    by eq. (19): k_b ~ [tan alpha_y, -tan alpha_x, 1]."""
    k_b = np.array([math.tan(alpha[1]), -math.tan(alpha[0]), 1.0])
    k_b /= np.linalg.norm(k_b)
    axis = np.cross([0.0, 0.0, 1.0], k_b)
    s = np.linalg.norm(axis)
    if s < 1e-15:
        return np.eye(3)
    return RotationMatrix(AngleAxis(math.atan2(s, k_b[2]), axis / s)).matrix()


_alpha = _vec(-0.52, 0.52)  # up to 30 deg per axis, the board's range


@PROPERTY
@given(alpha=_alpha, alpha_dot=_vec(-5.0, 5.0))
def test_compensator_keeps_the_waist_upright_on_a_tilted_base(alpha, alpha_dot):
    s = AttitudeCompensator()
    c = s.CreateDefaultContext()
    s.get_alpha_filter_input_port().FixValue(c, np.array(alpha))
    s.get_alpha_filter_dot_input_port().FixValue(c, np.array(alpha_dot))
    R_body = _assert_proper_rotation(s.get_R_body_output_port().Eval(c))
    R_W_waist = _swing(alpha) @ R_body
    np.testing.assert_allclose(R_W_waist[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_array_equal(s.get_q0_output_port().Eval(c), -np.array(alpha))


@PROPERTY
@given(alpha=_alpha)
def test_roll_pitch_compensator_undoes_the_gimbal_board(alpha):
    s = AttitudeCompensator(CompensatorParams(tilt_model="roll_pitch"))
    c = s.CreateDefaultContext()
    s.get_alpha_filter_input_port().FixValue(c, np.array(alpha))
    s.get_alpha_filter_dot_input_port().FixValue(c, np.zeros(2))
    R_body = _assert_proper_rotation(s.get_R_body_output_port().Eval(c))
    roll = alpha[0]
    pitch = math.atan(math.tan(alpha[1]) * math.cos(alpha[0]))
    R_WB = (RotationMatrix.MakeXRotation(roll) @ RotationMatrix.MakeYRotation(pitch)).matrix()
    np.testing.assert_allclose(R_WB @ R_body, np.eye(3), atol=1e-12)

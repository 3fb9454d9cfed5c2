"""The baseline estimators imu_pi and cop_integral on their ports, against their equations, and
in the controller (mode selection)."""

import math

import numpy as np
import pytest
from pydrake.math import RollPitchYaw, RotationMatrix

from slopebal_drake.systems.cop_integral_estimator import CopIntegralEstimator, CopIntegralParams
from slopebal_drake.systems.imu_pi_estimator import ImuPiEstimator, ImuPiParams, torso_inclination


def _quat(roll, pitch):
    q = RotationMatrix(RollPitchYaw(roll, pitch, 0.0)).ToQuaternion()
    return np.array([q.w(), q.x(), q.y(), q.z()])


def _steps(system, inputs: dict, n: int):
    """Run ``n`` discrete updates with fixed inputs; outputs after each update."""
    ctx = system.CreateDefaultContext()
    for name, value in inputs.items():
        system.GetInputPort(name).FixValue(ctx, value)
    out = []
    for _ in range(n):
        xd = system.EvalUniquePeriodicDiscreteUpdate(ctx)
        for i in range(xd.num_groups()):
            ctx.SetDiscreteState(i, xd.get_vector(i).CopyToVector())
        out.append({p: system.GetOutputPort(p).Eval(ctx).copy()
                    for p in ("alpha_est", "alpha_foot", "gate", "fault", "fault_count")})
    return out


# ---- imu_pi --------------------------------------------------------------------------------
def test_torso_inclination_follows_eq19_convention():
    # Rx(roll): the z axis tilts toward -y, alpha_x = atan2(-z_y, z_z) = roll.
    assert torso_inclination(_quat(0.1, 0.0)) == pytest.approx([0.1, 0.0], abs=1e-12)
    assert torso_inclination(_quat(0.0, -0.2)) == pytest.approx([0.0, -0.2], abs=1e-12)
    assert torso_inclination([0, 0, 0, 0]) is None
    assert torso_inclination([math.nan, 0, 0, 1]) is None
    # Not normalised: same answer.
    assert torso_inclination(3 * _quat(0.05, 0.07)) == pytest.approx(
        torso_inclination(_quat(0.05, 0.07)), abs=1e-12)


def test_imu_pi_matches_its_difference_equations():
    p = ImuPiParams(K_p=(0.4, 0.2), K_i=(1.5, 0.7), cutoff_hz=0.5)
    system = ImuPiEstimator(p)
    phi = torso_inclination(_quat(0.03, -0.05))
    out = _steps(system, {"imu_orientation": _quat(0.03, -0.05), "alpha_foot_in": [0.1, 0.2]},
                 500)
    a = math.exp(-2 * math.pi * 0.5 * p.T)
    phi_f, integral = np.zeros(2), np.zeros(2)
    for k in range(500):
        phi_f = a * phi_f + (1 - a) * phi
        integral = integral + np.array(p.K_i) * p.T * phi_f
        expected = np.array(p.K_p) * phi_f + integral
        assert out[k]["alpha_est"] == pytest.approx(expected, rel=1e-9, abs=1e-15)
        assert out[k]["gate"][0] == 1.0
    assert out[-1]["alpha_foot"] == pytest.approx([0.1, 0.2])  # pass-through
    assert out[-1]["fault_count"][0] == 0.0


def test_imu_pi_closed_loop_converges_to_the_slope():
    """With the torso tilt = slope - offset (an ideal compensator), the offset -> the slope."""
    p = ImuPiParams()
    system = ImuPiEstimator(p)
    x = np.zeros(8)
    slope = np.array([0.05, -0.12])
    for _ in range(40000):  # 40 s
        x, _ = system.step(x, slope - x[4:6])
    assert x[4:6] == pytest.approx(slope, abs=1e-4)


def test_imu_pi_anti_windup_and_limit():
    p = ImuPiParams(K_p=(0.0, 0.0), K_i=(50.0, 50.0), limit=0.2)
    system = ImuPiEstimator(p)
    x = np.zeros(8)
    for _ in range(3000):
        x, _ = system.step(x, np.array([1.0, -1.0]))
    # Conditional integration: the integral stops within one step (K_i T) below the limit.
    step = 50.0 * p.T
    assert 0.2 - step <= x[4] <= 0.2 and -0.2 <= x[5] <= -0.2 + step
    assert np.all(np.abs(x[2:4]) <= 0.2)
    assert x[6] == 0.0  # gate: held by anti-windup
    # Reversing the error unwinds at once (no stored excess).
    x, _ = system.step(x, np.array([-1.0, 1.0]))
    for _ in range(200):
        x, _ = system.step(x, np.array([-1.0, 1.0]))
    assert x[4] < 0.2 and x[5] > -0.2


def test_imu_pi_holds_on_an_invalid_quaternion():
    system = ImuPiEstimator()
    out = _steps(system, {"imu_orientation": [0.0, 0.0, 0.0, 0.0], "alpha_foot_in": [0, 0]}, 5)
    assert out[-1]["alpha_est"] == pytest.approx([0.0, 0.0])
    assert out[-1]["fault"][0] == 1.0 and out[-1]["fault_count"][0] == 5.0


@pytest.mark.parametrize("field, value", [("K_p", (-1.0, 0.0)), ("K_i", (0.0, -1.0)),
                                          ("cutoff_hz", 600.0), ("limit", 2.0), ("T", 0.0)])
def test_imu_pi_params_checked(field, value):
    with pytest.raises(ValueError, match=f"ImuPiParams.{field}"):
        ImuPiParams(**{field: value})


# ---- cop_integral --------------------------------------------------------------------------
def test_cop_integral_matches_its_equation_and_signs():
    p = CopIntegralParams(K_i=(2.0, 3.0))
    system = CopIntegralEstimator(p)
    cop = np.array([0.02, -0.01])  # COP ahead and to the right: pitch > 0, roll > 0
    out = _steps(system, {"p_cop": cop, "alpha_foot_in": [0.0, 0.0]}, 100)
    e = np.array([-cop[1], cop[0]])
    for k in range(100):
        expected = np.array(p.K_i) * p.T * e * (k + 1)
        assert out[k]["alpha_est"] == pytest.approx(expected, rel=1e-12)
    assert out[-1]["alpha_est"][0] > 0 and out[-1]["alpha_est"][1] > 0
    assert out[-1]["gate"][0] == 1.0


def test_cop_integral_error_saturation_and_anti_windup():
    p = CopIntegralParams(K_i=(100.0, 100.0), error_limit=0.01, limit=0.1)
    system = CopIntegralEstimator(p)
    assert system.cop_error([0.5, -0.5]) == pytest.approx([0.01, 0.01])
    x = np.zeros(4)
    x, _ = system.step(x, [0.5, 0.5])
    assert x[0:2] == pytest.approx([-100 * p.T * 0.01, 100 * p.T * 0.01])
    for _ in range(500):
        x, _ = system.step(x, [0.5, 0.5])
    assert x[0:2] == pytest.approx([-0.1, 0.1])  # clamped
    assert x[2] == 0.0
    x, _ = system.step(x, [-0.5, -0.5])  # leaves the limit at the first reversed step
    assert abs(x[0]) < 0.1 and abs(x[1]) < 0.1 and x[2] == 1.0


def test_cop_integral_closed_loop_converges_to_the_slope():
    """COP of the static pendulum x = l tan(slope - estimate): the estimate -> the slope."""
    system = CopIntegralEstimator()
    x, l = np.zeros(4), 0.53
    slope = np.array([-0.08, 0.15])
    for _ in range(60000):  # 60 s (time constant about 3 s at the default gain)
        d = slope - x[0:2]
        cop = [l * math.tan(d[1]), -l * math.tan(d[0])]
        x, _ = system.step(x, cop)
    assert x[0:2] == pytest.approx(slope, abs=1e-4)


def test_cop_integral_holds_on_nan():
    system = CopIntegralEstimator()
    out = _steps(system, {"p_cop": [math.nan, 0.0], "alpha_foot_in": [0, 0]}, 3)
    assert out[-1]["alpha_est"] == pytest.approx([0.0, 0.0])
    assert out[-1]["fault_count"][0] == 3.0


@pytest.mark.parametrize("field, value", [("K_i", (-1.0, 0.0)), ("error_limit", 0.0),
                                          ("limit", 3.0), ("cop_ref", (0.0,))])
def test_cop_integral_params_checked(field, value):
    with pytest.raises(ValueError, match=f"CopIntegralParams.{field}"):
        CopIntegralParams(**{field: value})


# ---- in the controller ---------------------------------------------------------------------
@pytest.mark.parametrize("mode, cls", [("imu_pi", ImuPiEstimator),
                                       ("cop_integral", CopIntegralEstimator)])
def test_mode_selects_the_baseline_block(mode, cls):
    from slopebal_drake.diagram import build_diagram
    from slopebal_drake.scenario import load_scenario

    s = load_scenario("flat_balance")
    s.controller.estimator_mode = mode
    loop = build_diagram(s)
    ctrl = loop.controller
    assert isinstance(ctrl.estimator, cls)
    assert ctrl.foot_estimator is not None and ctrl.foot_estimator.params.mode == "none"
    for port in ("estimator.alpha_est", "estimator.alpha_foot", "estimator.gate",
                 "estimator.fault_count", "foot_estimator.alpha_foot"):
        assert ctrl.diagram.HasOutputPort(port)
    # The filter reads the baseline's estimate, not the logic estimator's.
    (source, port), = [src for (system, index), src in ctrl.diagram.connection_map().items()
                       if system is ctrl.filter
                       and system.get_input_port(index).get_name() == "alpha_est"]
    assert source is ctrl.estimator
    assert port == ctrl.estimator.GetOutputPort("alpha_est").get_index()

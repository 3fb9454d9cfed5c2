"""The COM IK's two solvers: Newton (default) and SNOPT agree, and Newton falls back to SNOPT.

Accuracy (COM 0.5 mm, feet 0.1 mm / 0.1 deg) on the IK's own sweep is in
test_com_inverse_kinematics.py; here both solvers are compared on the same references.
"""

import math

import numpy as np
import pytest
from pydrake.math import RollPitchYaw

from slopebal_drake.systems.com_inverse_kinematics import ComIkParams, ComIkProgram

COM_TOL = 0.5e-3  # [m]
FOOT_POS_TOL = 0.1e-3  # [m]
FOOT_ANGLE_TOL = math.radians(0.1)  # [rad]


def _references(c0, n=60):
    t = np.arange(n) * 1e-3
    refs = []
    for tk in t:
        s = math.sin(2 * math.pi * 3 * tk)
        p = c0 + [0.015 * s, 0.008 * math.cos(2 * math.pi * 2 * tk), -0.002]
        quat = RollPitchYaw(0.03 * s, -0.08 * s, 0.0).ToQuaternion().wxyz()
        refs.append((p, quat))
    return refs


@pytest.fixture(scope="module")
def programs():
    return ComIkProgram(ComIkParams(solver="newton")), ComIkProgram(ComIkParams(solver="snopt"))


def test_newton_and_snopt_agree_and_meet_the_tolerances(programs):
    newton, snopt = programs
    q_n = q_s = None
    for p, quat in _references(newton.p_BCom_nominal):
        rn = newton.solve(p, quat, q_n)
        rs = snopt.solve(p, quat, q_s)
        assert rn.success and rs.success
        assert rn.solver == "newton" and not rn.fallback and rn.iterations >= 0
        assert rs.solver == "snopt" and rs.iterations == -1
        q_n, q_s = rn.q_ik, rs.q_ik
        for r in (rn, rs):
            e_com, e_pos, e_ang, e_waist = newton.errors(r.q_ik, p, quat)  # independent FK
            assert e_com < COM_TOL and e_pos < FOOT_POS_TOL and e_ang < FOOT_ANGLE_TOL
            assert e_waist <= newton.params.waist_angle_bound + 1e-9
        # Newton's own error report is forward kinematics of its solution.
        e = newton.errors(rn.q_ik, p, quat)
        assert rn.com_error == pytest.approx(e[0], abs=1e-9)
        assert rn.foot_position_error == pytest.approx(e[1], abs=1e-9)
        # The same solution branch: joint angles within the waist box's slack.
        np.testing.assert_allclose(rn.q, rs.q, atol=2e-3)


def test_newton_falls_back_to_snopt_and_counts_it():
    program = ComIkProgram(ComIkParams(newton_max_iterations=1))
    target = program.p_BCom_nominal + [0.03, -0.015, -0.004]  # a jump: > 1 Newton step
    result = program.solve(target, RollPitchYaw(0.0, 0.1, 0.0).ToQuaternion().wxyz())
    assert result.success and result.fallback and result.solver == "snopt"
    assert result.com_error < COM_TOL


def test_out_of_reach_fails_with_both(programs):
    for program in programs:
        result = program.solve(program.p_BCom_nominal + [0.3, 0.0, 0.0])
        assert not result.success


@pytest.mark.parametrize("field, value", [("solver", "ipopt"), ("newton_tol", 0.0),
                                          ("newton_max_iterations", 0)])
def test_bad_solver_params_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ComIkParams(**{field: value})

"""The COM IK's two solvers: Newton (default) and SNOPT agree, and Newton falls back to SNOPT.

Accuracy (COM 0.5 mm, feet 0.1 mm / 0.1 deg) on the IK's own sweep is in
test_com_inverse_kinematics.py; here both solvers are compared on the same references.
"""

import math

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix
from test_com_inverse_kinematics import _Fk

from slopebal_drake.systems.com_inverse_kinematics import ComIkParams, ComIkProgram

COM_TOL = 0.5e-3  # [m]
# The soles in B (docs/design.md): 0.0726 m either side of the centre line, 0.025 m up (the F/T
# frame above the sole); typed here, not read from the program under test.
P_BL = np.array([0.0, 0.0726, 0.025])
P_BR = np.array([0.0, -0.0726, 0.025])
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


def _fk_errors(fk, q_ik, p_BCom, quat):
    """(COM, foot position, foot angle, waist angle) errors of ``q_ik`` by a separate plant's
    forward kinematics, against the targets and the soles typed above."""
    X_BL, X_BR, p_com, R_BP = fk.absolute(q_ik)
    e_pos = max(np.linalg.norm(X_BL.translation() - P_BL),
                np.linalg.norm(X_BR.translation() - P_BR))
    e_ang = max(X_BL.rotation().ToAngleAxis().angle(), X_BR.rotation().ToAngleAxis().angle())
    e_waist = RotationMatrix(Quaternion(quat)).InvertAndCompose(R_BP).ToAngleAxis().angle()
    return np.linalg.norm(p_com - p_BCom), e_pos, e_ang, e_waist


def test_newton_and_snopt_agree_and_meet_the_tolerances(programs):
    newton, snopt = programs
    fk = _Fk()
    q_n = q_s = None
    for p, quat in _references(newton.p_BCom_nominal):
        rn = newton.solve(p, quat, q_n)
        rs = snopt.solve(p, quat, q_s)
        assert rn.success and rs.success
        assert rn.solver == "newton" and not rn.fallback and rn.iterations >= 0
        assert rs.solver == "snopt" and rs.iterations == -1
        q_n, q_s = rn.q_ik, rs.q_ik
        for r in (rn, rs):
            e_com, e_pos, e_ang, e_waist = _fk_errors(fk, r.q_ik, p, quat)
            assert e_com < COM_TOL and e_pos < FOOT_POS_TOL and e_ang < FOOT_ANGLE_TOL
            assert e_waist <= newton.params.waist_angle_bound + 1e-9
        # Newton's own error report is forward kinematics of its solution.
        e = _fk_errors(fk, rn.q_ik, p, quat)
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

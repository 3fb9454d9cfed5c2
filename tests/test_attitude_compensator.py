"""AttitudeCompensator (eqs. 22-25) on its ports.

The board orientations and the quaternion-to-matrix conversion are written out here with numpy
(Rodrigues' formula, elementary rotations), not with the package or Drake's rotation types.
"""

import math

import numpy as np
import pytest

from slopebal_drake.systems import AttitudeCompensator, CompensatorParams, load_params

RNG_SEED = 4242
GRID_DEG = np.arange(-20.0, 20.0 + 1e-9, 2.5)  # 17 x 17 = 289 inclinations
TOL_DEG = 0.01


def _rodrigues(axis, angle):
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _Rx(a):
    return _rodrigues(np.array([1.0, 0, 0]), a)


def _Ry(a):
    return _rodrigues(np.array([0, 1.0, 0]), a)


def _quat_to_matrix(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _alpha_of(R_WB):
    """Eq. (19) (errata applied) on B's z axis in W."""
    k = R_WB[:, 2]
    return np.array([math.atan2(-k[1], k[2]), math.atan2(k[0], k[2])])


def _swing_board(alpha):
    """B tilted about a horizontal axis so that (19) reads alpha: k_b ~ [tan a_y, -tan a_x, 1]."""
    k = np.array([math.tan(alpha[1]), -math.tan(alpha[0]), 1.0])
    k /= np.linalg.norm(k)
    axis = np.cross([0, 0, 1.0], k)
    s = np.linalg.norm(axis)
    return np.eye(3) if s == 0 else _rodrigues(axis / s, math.atan2(s, k[2]))


def _angle_deg(R):
    return math.degrees(math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def _tilt_deg(R):
    return math.degrees(math.acos(np.clip(R[2, 2], -1, 1)))


class _Eval:
    def __init__(self, params=None):
        self.s = AttitudeCompensator(params)
        self.c = self.s.CreateDefaultContext()
        self.s.get_alpha_filter_dot_input_port().FixValue(self.c, [0.0, 0.0])

    def R_body(self, alpha):
        self.s.get_alpha_filter_input_port().FixValue(self.c, alpha)
        q = self.s.get_R_body_output_port().Eval(self.c)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        return _quat_to_matrix(q)


def test_ports_and_equilibrium_22():
    s = AttitudeCompensator()
    assert [(s.get_input_port(i).get_name(), s.get_input_port(i).size()) for i in range(2)] == [
        ("alpha_filter", 2),
        ("alpha_filter_dot", 2),
    ]
    assert [(s.get_output_port(i).get_name(), s.get_output_port(i).size()) for i in range(3)] == [
        ("q0", 2),
        ("q0_dot", 2),
        ("R_body", 4),
    ]
    assert s.HasDirectFeedthrough(0, 0) and s.HasDirectFeedthrough(1, 1)
    assert not s.HasDirectFeedthrough(1, 0) and not s.HasDirectFeedthrough(0, 1)
    c = s.CreateDefaultContext()
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(200):
        a, a_dot = rng.uniform(-0.4, 0.4, 2), rng.normal(0, 1, 2)
        s.get_alpha_filter_input_port().FixValue(c, a)
        s.get_alpha_filter_dot_input_port().FixValue(c, a_dot)
        np.testing.assert_array_equal(s.get_q0_output_port().Eval(c), -a)
        np.testing.assert_array_equal(s.get_q0_dot_output_port().Eval(c), -a_dot)


def test_identity_on_flat_ground():
    for mode in ("paper", "roll_pitch"):
        e = _Eval(CompensatorParams(tilt_model=mode))
        e.s.get_alpha_filter_input_port().FixValue(e.c, [0.0, 0.0])
        np.testing.assert_array_equal(e.s.get_R_body_output_port().Eval(e.c), [1, 0, 0, 0])
        assert _angle_deg(e.R_body([1e-12, -3e-12])) < 1e-9  # small-angle branch


def test_upright_in_world_on_a_20_deg_grid():
    """With B tilted by alpha (about a horizontal axis, which is what the two angles of (19)
    describe), R_WB R_body is the identity within 0.01 deg on a 17 x 17 grid up to 20 deg."""
    e = _Eval()
    worst = 0.0
    for ax in GRID_DEG:
        for ay in GRID_DEG:
            alpha = np.radians([ax, ay])
            R_WB = _swing_board(alpha)
            np.testing.assert_allclose(_alpha_of(R_WB), alpha, atol=1e-12)
            worst = max(worst, _angle_deg(R_WB @ e.R_body(alpha)))
    assert worst < TOL_DEG, worst


def test_sign_on_single_axes():
    """Board pitched front-down by b (alpha_y = b): waist pitched back in B, R_body = Ry(-b);
    rolled by a: R_body = Rx(-a).  Same for both tilt models."""
    for mode in ("paper", "roll_pitch"):
        e = _Eval(CompensatorParams(tilt_model=mode))
        for deg in GRID_DEG:
            b = math.radians(deg)
            np.testing.assert_allclose(e.R_body([0.0, b]), _Ry(-b), atol=1e-12)
            np.testing.assert_allclose(e.R_body([b, 0.0]), _Rx(-b), atol=1e-12)


def test_gimbal_board_roll_then_pitch():
    """The project's board: R_WB = Rx(roll) Ry(pitch), alpha read by (19).  Tilt model
    ``roll_pitch`` keeps the waist level (and unrotated) within 0.01 deg on the 20 deg grid;
    the paper's formula undoes a tilt about one horizontal axis (_swing_board, see the test
    above), which the gimbal's two tilts are not: the waist's tilt is that of
    R_WB _swing_board(alpha)^T, zero on single axes and growing with the third power of the
    angles (0.027 deg at 5/5 deg, 0.21 at 10/10, 1.67 at the grid's corner: documented)."""
    paper, exact = _Eval(), _Eval(CompensatorParams(tilt_model="roll_pitch"))
    tilt_paper = {}
    worst_exact = 0.0
    for roll in GRID_DEG:
        for pitch in GRID_DEG:
            R_WB = _Rx(math.radians(roll)) @ _Ry(math.radians(pitch))
            alpha = _alpha_of(R_WB)
            worst_exact = max(worst_exact, _angle_deg(R_WB @ exact.R_body(alpha)))
            tilt_paper[(roll, pitch)] = _tilt_deg(R_WB @ paper.R_body(alpha))
            expected = _tilt_deg(R_WB @ _swing_board(alpha).T)
            assert tilt_paper[(roll, pitch)] == pytest.approx(expected, abs=1e-6), (roll, pitch)
    assert worst_exact < TOL_DEG, worst_exact
    assert max(v for (r, p), v in tilt_paper.items() if r == 0 or p == 0) < TOL_DEG
    # the third-order growth: doubling both angles multiplies the tilt by about 2^3
    assert 6.0 < tilt_paper[(10.0, 10.0)] / tilt_paper[(5.0, 5.0)] < 10.0


def test_scalar_conversion_and_derivative_at_flat_ground():
    """ToAutoDiffXd; at alpha = 0, d(quat xyz)/d(alpha) = -I/2 (R_body ~ rotation by -alpha)."""
    from pydrake.autodiffutils import ExtractGradient, InitializeAutoDiff

    for mode in ("paper", "roll_pitch"):
        s = AttitudeCompensator(CompensatorParams(tilt_model=mode))
        ad = s.ToAutoDiffXd()
        assert ad is not None
        c = ad.CreateDefaultContext()
        ad.get_input_port(1).FixValue(c, np.zeros(2))
        ad.get_input_port(0).FixValue(c, InitializeAutoDiff(np.zeros(2)).flatten())
        grad = ExtractGradient(ad.get_output_port(2).Eval(c))
        np.testing.assert_allclose(grad, [[0, 0], [-0.5, 0], [0, -0.5], [0, 0]], atol=1e-12)
        # Away from zero: AutoDiff gradient equals central differences of the float system.
        a0 = np.array([0.1, -0.2])
        ad.get_input_port(0).FixValue(c, InitializeAutoDiff(a0).flatten())
        grad = ExtractGradient(ad.get_output_port(2).Eval(c))
        e = _Eval(CompensatorParams(tilt_model=mode))
        fd = np.zeros((4, 2))
        for j in range(2):
            h = np.zeros(2)
            h[j] = 1e-6
            for sign in (1, -1):
                e.s.get_alpha_filter_input_port().FixValue(e.c, a0 + sign * h)
                fd[:, j] += sign * e.s.get_R_body_output_port().Eval(e.c) / 2e-6
        np.testing.assert_allclose(grad, fd, atol=1e-8)


def test_bad_tilt_model_and_yaml():
    with pytest.raises(ValueError, match="tilt_model"):
        CompensatorParams(tilt_model="yaw")
    assert load_params(CompensatorParams, data="tilt_model: roll_pitch").tilt_model == "roll_pitch"

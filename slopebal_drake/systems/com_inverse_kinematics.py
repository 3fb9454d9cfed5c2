"""COM inverse kinematics: joint references that put the COM and the waist where asked, in B.

The last block of the paper's Fig. 2 turns the admittance's COM reference ``p_BCom_d`` (eq. 15)
and the compensator's waist orientation ``R_body`` (eqs. 24, 25) into the joint position
references of the position-controlled motors, with both feet kept at their stance poses in the
base frame ``B``.  It runs Drake's ``InverseKinematics`` on the controller's kinematic model (the
rigid URDF, link-side angles), whose world frame *is* ``B``.

Formulation (measured, see the class docstring): the upper body (waist, arms) is locked at its
nominal posture, leaving the 12 leg joints and the floating pelvis free; each foot is pinned by
6 independent point equalities; the COM by a ``ComPositionConstraint`` with a 3-vector slack
fixed by a bounding box; and the waist (pelvis) orientation by a bounding box on the pelvis
quaternion, a linear constraint whose bounds are updated in place each tick. The program is
built once; only bounds and the initial guess change.

Solver (``ComIkParams.solver``, default ``"newton"``): with the pelvis quaternion pinned to
``R_body``, the problem is square (15 unknowns: pelvis position and the 12 leg joints; 15
equations: each foot's position and orientation, the COM), so it is solved first by Newton's
method on Drake's kinematics (forward kinematics and Jacobians of the same plant, the Jacobian's
inverse reused across ticks while it contracts the residual by 20x per step), warm-started from the
last solution: typically 1 to 2 steps and 0.1 to 0.2 ms per solve instead of 1.2 to 2 ms for SNOPT.
If Newton does not reach ``newton_tol`` within ``newton_max_iterations`` steps, or a leg joint
ends outside its limits, the SNOPT program above is solved instead (counted as a fallback), so
the joint limits and the failure semantics are those of the SNOPT formulation.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import ComPositionConstraint, InverseKinematics
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.solvers import SnoptSolver, SolverOptions
from pydrake.systems.framework import LeafSystem

from slopebal_drake.robot import model as m

from ._params import as_count, check_positive, set_frozen

_OWNER = "ComIkParams"

#: Ways to form the velocity reference ``v_d``: ``backward_difference`` is
#: ``(q_d(i) - q_d(i-1)) / T`` (zero on a held tick); ``zero`` always outputs zeros;
#: ``lowpass`` is the backward difference through a first-order low-pass,
#: ``v_d(i) = a v_d(i-1) + (1 - a) (q_d(i) - q_d(i-1)) / T``, ``a = exp(-2 pi f_c T)``
#: (``velocity_cutoff_hz``; zero on a held tick).
VELOCITY_MODES = ("backward_difference", "zero", "lowpass")

#: Solvers of :class:`ComIkProgram`: ``newton`` (Newton iterations on the square system, SNOPT
#: as the fallback) or ``snopt`` (Drake's ``InverseKinematics`` program solved by SNOPT only).
SOLVERS = ("newton", "snopt")


@dataclass(frozen=True)
class ComIkParams:
    """Parameters of :class:`ComInverseKinematics` and :class:`ComIkProgram`.

    The ``check_*`` tolerances are applied *after* each solve, on forward kinematics of the
    solution; a solution that misses any of them is treated as a failure (never sent).  They are
    tighter than the acceptance figures (COM 0.5 mm, feet 0.1 mm and 0.1 deg); the solver's
    own tolerances are tighter still (measured errors are about 1e-6 m, see the class docstring).

    Source of the defaults: none is in the paper (it defers the COM IK to its reference [14]);
    all are this project's choices, measured on the controller model (see the module and class
    docstrings).  :func:`slopebal_drake.diagram.controller_params_from_scenario` sets ``T``
    from the scenario's ``controller.period_s``; the other fields keep these defaults.
    """

    T: float = 1e-3  # update period [s]; COMAN's 1 kHz loop (not in the paper, paper_notes.md)
    waist_quaternion_tol: float = 1e-5  # half-width of the box on the pelvis quaternion [-]
    # (each of w, x, y, z); the waist orientation error is then <= 2 acos(1 - 2 tol^2) ~ 4 tol
    # [rad] (4e-5 rad = 0.0023 deg by default).  Must be > 0.
    foot_point_offset: float = 0.1  # distance of the two auxiliary foot points [m]
    major_feasibility_tol: float = 1e-6  # SNOPT "Major feasibility tolerance" [-]
    major_optimality_tol: float = 1e-4  # SNOPT "Major optimality tolerance" [-]
    major_iterations_limit: int = 100  # SNOPT "Major iterations limit" [-]
    check_com_tol: float = 2e-4  # accepted COM position error [m]
    check_foot_position_tol: float = 5e-5  # accepted foot (F/T frame origin) error [m]
    check_foot_angle_tol: float = 1e-3  # accepted foot orientation error [rad] (0.057 deg)
    velocity: str = "backward_difference"  # v_d mode, one of VELOCITY_MODES
    velocity_cutoff_hz: float = 20.0  # f_c of the "lowpass" v_d [Hz], in (0, 1 / (2 T))
    solver: str = "newton"  # one of SOLVERS; "newton" falls back to SNOPT when it fails
    newton_tol: float = 1e-6  # Newton's residual tolerance: every foot position [m], foot
    # rotation-vector [rad] and COM [m] component of the residual within it
    newton_max_iterations: int = 8  # Newton steps before falling back to SNOPT [-]

    def __post_init__(self):
        for name in (
            "T",
            "waist_quaternion_tol",
            "foot_point_offset",
            "major_feasibility_tol",
            "major_optimality_tol",
            "check_com_tol",
            "check_foot_position_tol",
            "check_foot_angle_tol",
            "newton_tol",
            "velocity_cutoff_hz",
        ):
            set_frozen(self, name, check_positive(_OWNER, name, getattr(self, name)))
        if self.velocity_cutoff_hz >= 0.5 / self.T:
            raise ValueError(
                f"{_OWNER}.velocity_cutoff_hz = {self.velocity_cutoff_hz:g} Hz must be below "
                f"the Nyquist frequency 1 / (2 T) = {0.5 / self.T:g} Hz"
            )
        if self.waist_quaternion_tol >= 0.1:
            raise ValueError(
                f"{_OWNER}.waist_quaternion_tol = {self.waist_quaternion_tol:g} must be < 0.1 "
                "(a small positive bound on the quaternion components)"
            )
        for name in ("major_iterations_limit", "newton_max_iterations"):
            set_frozen(self, name, as_count(_OWNER, name, getattr(self, name)))
        if self.velocity not in VELOCITY_MODES:
            raise ValueError(
                f"{_OWNER}.velocity must be one of {', '.join(VELOCITY_MODES)} "
                f"(got {self.velocity!r})"
            )
        if self.solver not in SOLVERS:
            raise ValueError(
                f"{_OWNER}.solver must be one of {', '.join(SOLVERS)} (got {self.solver!r})"
            )

    @property
    def waist_angle_bound(self) -> float:
        """Largest waist orientation error the quaternion box admits [rad]."""
        eps = self.waist_quaternion_tol
        return 2.0 * math.acos(max(-1.0, 1.0 - 2.0 * eps * eps))


@dataclass(frozen=True)
class ComIkResult:
    """One solve of :class:`ComIkProgram`.

    Attributes:
        success: the solver converged and the solution passed the post-solve checks.
        q_ik: positions of the IK plant (``[qw qx qy qz x y z, joints]``, pelvis pose in B).
        q: link-side joint angles (23, :data:`~slopebal_drake.robot.model.JOINT_NAMES` order)
            [rad], computed from ``q_ik`` on first access (the closed loop never reads it).
        solution_result: Drake's ``SolutionResult`` name (e.g. ``kSolutionFound``).
        snopt_info: SNOPT's exit code (1 = optimality conditions satisfied).
        com_error: |COM - target| [m] of the returned ``q_ik``.
        foot_position_error: largest |foot origin - target| of the two feet [m].
        foot_angle_error: largest foot orientation error [rad].
        waist_angle_error: pelvis orientation error w.r.t. ``R_body`` [rad].
        wall_time: wall-clock time of the solve call (bounds, guess, Solve) [s].
        solver_time: SNOPT's own ``solve_time``, or the Newton iterations' wall time [s].
        solver: ``"newton"`` or ``"snopt"``: which solver produced ``q_ik``.
        iterations: Newton steps taken (0: the guess already met the tolerance); -1 when SNOPT
            produced the result (pydrake does not expose SNOPT's iteration count).
        fallback: Newton was tried first and did not give an accepted solution, so SNOPT ran.
    """

    success: bool
    q_ik: np.ndarray
    solution_result: str
    snopt_info: int
    com_error: float
    foot_position_error: float
    foot_angle_error: float
    waist_angle_error: float
    wall_time: float
    solver_time: float
    solver: str = "snopt"
    iterations: int = -1
    fallback: bool = False
    link_map: object = field(default=None, repr=False, compare=False)  # gives q from q_ik

    @functools.cached_property
    def q(self) -> np.ndarray:
        return self.link_map.joint_positions(self.q_ik)


# Newton: a step whose residual is above this fraction of the previous one makes the next step
# use a Jacobian evaluated afresh (otherwise the last one is reused, also across solves).
_NEWTON_CONTRACTION = 0.05
_NEWTON_MAX_STEP = 0.2  # [rad] or [m], largest component of one Newton step


def _selection(S) -> np.ndarray | None:
    """Column index per row if ``S`` is a 0/1 selection matrix (one 1 per row), else None."""
    S = np.asarray(S)
    ones = S == 1.0
    if np.all((S == 0.0) | ones) and np.all(ones.sum(axis=1) == 1):
        return np.argmax(ones, axis=1)
    return None


def _as_quaternion_wxyz(R_body) -> np.ndarray:
    """Unit quaternion wxyz (4,) from a quaternion (4), RotationMatrix or Quaternion."""
    if isinstance(R_body, RotationMatrix):
        return R_body.ToQuaternion().wxyz()
    if isinstance(R_body, Quaternion):
        return np.asarray(R_body.wxyz(), dtype=float)
    q = np.asarray(R_body, dtype=float).reshape(4)
    n = math.sqrt(float(q @ q))
    if not (math.isfinite(n) and n > 1e-6):
        raise ValueError(f"R_body must be a non-zero quaternion wxyz (got {q})")
    return q / n


class ComIkProgram:
    """The COM inverse-kinematics program, built once, solved for new targets in place.

    Decision variables: the IK plant's 30 positions (pelvis quaternion and position in ``B``,
    then the joints; waist and arm joints locked at ``posture``) and a 3-vector COM slack ``r``.
    Constraints (all in ``B``, the IK plant's world frame):

    - each foot frame ``l_foot`` / ``r_foot`` (the F/T sensor frame, parallel to the sole) at
      its stance pose ``p_BS = (0, +-0.0726, 0.025)`` m, ``R_BS = I``, by 6 independent point
      equalities: the frame origin (3), the point ``(d, 0, 0)`` in y and z (2) and the point
      ``(0, d, 0)`` in z (1), ``d = params.foot_point_offset``;
    - ``ComPositionConstraint`` (COM of the *whole* robot model, every body) ``= r``, and
      ``r`` fixed to the target by a bounding box;
    - the pelvis quaternion ``q[0:4]`` within ``+-params.waist_quaternion_tol`` of
      ``R_body``'s quaternion (sign chosen nearest the initial guess), plus Drake's unit-quaternion
      constraint and the joint limits.

    This is a square problem: 15 free unknowns (12 leg joints, pelvis position) for 15 equalities
    (12 foot, 3 COM) once the quaternion is pinned; no cost.

    Args:
        params: :class:`ComIkParams`.
        posture: link-side posture (23, ``JOINT_NAMES``) [rad] whose waist and arm angles are
            locked; default :func:`~slopebal_drake.robot.model.nominal_posture_vector`.
    """

    def __init__(self, params: ComIkParams | None = None, posture: Sequence[float] | None = None):
        self.params = ComIkParams() if params is None else params
        p = self.params
        self.plant, self.instance = m.make_controller_plant()
        plant = self.plant
        self.posture = (
            m.nominal_posture_vector() if posture is None else np.asarray(posture, dtype=float)
        )
        if self.posture.shape != (m.NUM_JOINTS,):
            raise ValueError(f"posture must have {m.NUM_JOINTS} angles (got {self.posture.shape})")
        self.link_map = m.LinkSideMap(plant, self.instance)
        self._pelvis = plant.GetBodyByName(m.PELVIS_BODY, self.instance)
        self._feet = [plant.GetFrameByName(n, self.instance) for n in m.FOOT_BODIES]
        self._p_BF = [m.P_BS_LEFT.copy(), m.P_BS_RIGHT.copy()]  # foot targets, R_BF = I
        W = plant.world_frame()

        context = plant.CreateDefaultContext()
        m.set_joint_posture(plant, context, self.instance, self.posture)
        plant.SetFreeBodyPose(
            context,
            self._pelvis,
            m.pelvis_pose_for_stance(plant, context, self.instance, RigidTransform()),
        )
        #: IK positions of ``posture`` with the feet at their stance poses (pelvis pose in B).
        self.q_ik_nominal = plant.GetPositions(context).copy()
        #: COM of ``posture`` in B [m].
        self.p_BCom_nominal = plant.CalcCenterOfMassPositionInWorld(context).copy()
        self.locked_joints = tuple(n for n in m.JOINT_NAMES if n[2:] not in m.LEG_JOINTS)
        for name in self.locked_joints:
            plant.GetJointByName(name, self.instance).Lock(context)

        self._ik = InverseKinematics(plant, context, with_joint_limits=True)
        ik = self._ik
        self.prog = ik.get_mutable_prog()
        self.q_var = ik.q()
        d, inf = p.foot_point_offset, np.inf
        for frame, p_BF in zip(self._feet, self._p_BF, strict=True):
            ik.AddPositionConstraint(frame, np.zeros(3), W, p_BF, p_BF)
            ik.AddPositionConstraint(
                frame, [d, 0.0, 0.0], W, [-inf, p_BF[1], p_BF[2]], [inf, p_BF[1], p_BF[2]]
            )
            ik.AddPositionConstraint(
                frame, [0.0, d, 0.0], W, [-inf, -inf, p_BF[2]], [inf, inf, p_BF[2]]
            )
        self.r_var = self.prog.NewContinuousVariables(3, "p_BCom")
        self.prog.AddConstraint(
            ComPositionConstraint(plant, None, W, ik.context()),
            np.concatenate([self.q_var, self.r_var]),
        )
        c0 = self.p_BCom_nominal
        self._com_box = self.prog.AddBoundingBoxConstraint(c0, c0, self.r_var)
        q0 = self.q_ik_nominal[0:4]
        eps = p.waist_quaternion_tol
        self._quat_box = self.prog.AddBoundingBoxConstraint(q0 - eps, q0 + eps, self.q_var[0:4])

        self._solver = SnoptSolver()
        if not self._solver.available():
            raise RuntimeError("ComIkProgram needs SNOPT (pydrake's SnoptSolver is unavailable)")
        self._options = SolverOptions()
        sid = self._solver.solver_id()
        self._options.SetOption(sid, "Major feasibility tolerance", p.major_feasibility_tol)
        self._options.SetOption(sid, "Major optimality tolerance", p.major_optimality_tol)
        self._options.SetOption(sid, "Major iterations limit", p.major_iterations_limit)
        self._check_context = plant.CreateDefaultContext()
        self._setup_newton()

    def _setup_newton(self) -> None:
        """Index sets, work arrays and the context of the Newton solver."""
        plant = self.plant
        self._W = plant.world_frame()
        self._newton_context = plant.CreateDefaultContext()
        fq = self._pelvis.floating_positions_start()
        fv = self._pelvis.floating_velocities_start_in_v()
        free_q, free_v = [fq + 4, fq + 5, fq + 6], [fv + 3, fv + 4, fv + 5]  # pelvis position
        for name in m.JOINT_NAMES:
            if name[2:] in m.LEG_JOINTS:
                joint = plant.GetJointByName(name, self.instance)
                free_q.append(joint.position_start())
                free_v.append(joint.velocity_start())
        self._free_q = np.array(free_q, dtype=int)
        self._free_v = np.array(free_v, dtype=int)
        self._leg_q = self._free_q[3:]
        self._leg_lower = plant.GetPositionLowerLimits()[self._leg_q]
        self._leg_upper = plant.GetPositionUpperLimits()[self._leg_q]
        self._leg_lower_list = self._leg_lower.tolist()
        self._leg_upper_list = self._leg_upper.tolist()
        locked = [plant.GetJointByName(n, self.instance).position_start()
                  for n in self.locked_joints]
        self._locked_q = np.array(locked, dtype=int)
        self._locked_values = self.q_ik_nominal[self._locked_q].copy()
        self._r = np.zeros(15)  # residual [rot_l, p_l, rot_r, p_r, com]
        self._zero3 = np.zeros(3)
        self._Jinv = None  # inverse of the last Newton Jacobian (15 x 15), reused
        self._p_BF_lists = [p.tolist() for p in self._p_BF]
        self._trace = (3.0, 3.0)  # trace of each foot's R_BF at the last residual

    def _residual(self, q, target) -> float:
        """Fill ``self._r`` with the targets' errors at ``q``; returns its largest |entry|.

        Per foot: the rotation vector (to first order) that takes ``R_BF`` to the identity, and
        ``p_target - p_BF``; then ``p_target - p_BCom`` (``target``: 3 floats).
        """
        plant, ctx, W = self.plant, self._newton_context, self._W
        plant.SetPositions(ctx, q)
        (l0, l1, l2), (r0, r1, r2) = (
            plant.CalcRelativeTransform(ctx, W, frame).GetAsMatrix34().tolist()
            for frame in self._feet
        )
        (pl_x, pl_y, pl_z), (pr_x, pr_y, pr_z) = self._p_BF_lists
        (t_x, t_y, t_z) = target
        c_x, c_y, c_z = plant.CalcCenterOfMassPositionInWorld(ctx).tolist()
        c = (t_x - c_x, t_y - c_y, t_z - c_z)
        r = [
            0.5 * (l1[2] - l2[1]), 0.5 * (l2[0] - l0[2]), 0.5 * (l0[1] - l1[0]),
            pl_x - l0[3], pl_y - l1[3], pl_z - l2[3],
            0.5 * (r1[2] - r2[1]), 0.5 * (r2[0] - r0[2]), 0.5 * (r0[1] - r1[0]),
            pr_x - r0[3], pr_y - r1[3], pr_z - r2[3],
            *c,
        ]
        self._r[:] = r
        self._trace = (l0[0] + l1[1] + l2[2], r0[0] + r1[1] + r2[2])
        return max(map(abs, r))

    def _refresh_jacobian(self) -> bool:
        """Jacobian of the residual's targets w.r.t. the free coordinates, at the context's q."""
        plant, ctx, W, z = self.plant, self._newton_context, self._W, self._zero3
        kV = JacobianWrtVariable.kV
        J = np.vstack([
            plant.CalcJacobianSpatialVelocity(ctx, kV, self._feet[0], z, W, W),
            plant.CalcJacobianSpatialVelocity(ctx, kV, self._feet[1], z, W, W),
            plant.CalcJacobianCenterOfMassTranslationalVelocity(ctx, kV, W, W),
        ])[:, self._free_v]
        try:
            Jinv = np.linalg.inv(J)
        except np.linalg.LinAlgError:
            Jinv = None
        self._Jinv = Jinv if Jinv is not None and np.isfinite(Jinv).all() else None
        return self._Jinv is not None

    def _solve_newton(self, target, quat, guess):
        """Newton's method on the square system; None if it fails (then SNOPT runs).

        The pelvis quaternion is pinned to ``quat`` and the locked joints to ``posture``; the 15
        free coordinates (pelvis position, 12 leg joints) solve the 15 equations (each foot's
        position and orientation, the COM).  Converged when every residual component is within
        ``params.newton_tol``; rejected if that takes more than ``params.newton_max_iterations``
        steps or a leg joint ends outside its limits.

        Returns:
            (q_ik, steps, (com, foot position, foot angle, waist angle errors)) or None.
        """
        p = self.params
        q = np.array(guess, dtype=float)
        q[self._locked_q] = self._locked_values
        q[0:4] = quat
        free, r = self._free_q, self._r
        target = target.tolist()  # Python floats in the residual (no numpy call per use)
        e = self._residual(q, target)
        steps = 0
        while not e <= p.newton_tol:  # also stops on NaN
            if steps == p.newton_max_iterations or not math.isfinite(e):
                return None
            if self._Jinv is None and not self._refresh_jacobian():
                return None
            dq = self._Jinv @ r
            largest = max(map(abs, dq.tolist()))
            if largest > _NEWTON_MAX_STEP:
                dq *= _NEWTON_MAX_STEP / largest
            q[free] += dq
            steps += 1
            e_new = self._residual(q, target)
            if not e_new <= _NEWTON_CONTRACTION * e:
                self._Jinv = None  # evaluate it afresh at the new q for the next step
            e = e_new
        if any(not lo <= x <= hi for x, lo, hi in  # also rejects NaN
               zip(q[self._leg_q].tolist(), self._leg_lower_list, self._leg_upper_list,
                   strict=True)):
            return None
        # The last residual is forward kinematics of q itself: its errors are the checks'.
        r = r.tolist()
        e_com = math.sqrt(r[12] ** 2 + r[13] ** 2 + r[14] ** 2)
        e_pos = math.sqrt(max(r[3] ** 2 + r[4] ** 2 + r[5] ** 2,
                              r[9] ** 2 + r[10] ** 2 + r[11] ** 2))
        e_ang = max(  # angle = atan2(|sin| , cos) of each foot's rotation
            math.atan2(math.sqrt(r[k] ** 2 + r[k + 1] ** 2 + r[k + 2] ** 2),
                       0.5 * (trace - 1.0))
            for k, trace in zip((0, 6), self._trace, strict=True)
        )
        return q, steps, (e_com, e_pos, e_ang, 0.0)  # pelvis quaternion = quat exactly

    @property
    def num_positions(self) -> int:
        """Size of ``q_ik`` (30)."""
        return self.plant.num_positions()

    def q_ik_from_posture(self, q: Sequence[float]) -> np.ndarray:
        """IK positions for link-side posture ``q`` (23) with the feet flat at their B poses.

        The pelvis pose comes from :func:`~slopebal_drake.robot.model.pelvis_pose_for_stance`;
        the posture's feet must be flat and coplanar (true for the nominal posture).
        """
        plant, ctx = self.plant, self._check_context
        m.set_joint_posture(plant, ctx, self.instance, np.asarray(q, dtype=float))
        plant.SetFreeBodyPose(
            ctx, self._pelvis, m.pelvis_pose_for_stance(plant, ctx, self.instance, RigidTransform())
        )
        return plant.GetPositions(ctx).copy()

    def errors(self, q_ik, p_BCom, quat_wxyz) -> tuple[float, float, float, float]:
        """Forward-kinematics errors of ``q_ik`` w.r.t. the targets.

        Returns:
            (COM error [m], largest foot position error [m], largest foot angle error [rad],
            waist angle error [rad]).
        """
        plant, ctx = self.plant, self._check_context
        plant.SetPositions(ctx, q_ik)
        W = plant.world_frame()
        e_com = float(np.linalg.norm(plant.CalcCenterOfMassPositionInWorld(ctx) - p_BCom))
        e_pos = e_ang = 0.0
        for frame, p_BF in zip(self._feet, self._p_BF, strict=True):
            X = plant.CalcRelativeTransform(ctx, W, frame)
            e_pos = max(e_pos, float(np.linalg.norm(X.translation() - p_BF)))
            e_ang = max(e_ang, float(X.rotation().ToAngleAxis().angle()))
        R_BP = plant.CalcRelativeTransform(ctx, W, self._pelvis.body_frame()).rotation()
        R_target = RotationMatrix(Quaternion(quat_wxyz))
        e_waist = float(R_target.InvertAndCompose(R_BP).ToAngleAxis().angle())
        return e_com, e_pos, e_ang, e_waist

    def solve(self, p_BCom, R_body=None, q_guess=None) -> ComIkResult:
        """Solve for COM ``p_BCom`` (3, in B) [m] and waist orientation ``R_body`` in B.

        Args:
            p_BCom: COM target in B [m].
            R_body: pelvis orientation in B: quaternion wxyz (4), RotationMatrix or Quaternion;
                identity if None.
            q_guess: initial guess of the IK positions (``num_positions``); default the nominal.

        Returns:
            :class:`ComIkResult`; ``success`` is False if the solver did not converge or the
            solution misses a ``check_*`` tolerance of the params.
        """
        p = self.params
        t0 = time.perf_counter()
        target = np.asarray(p_BCom, dtype=float).reshape(3)
        quat = np.array([1.0, 0.0, 0.0, 0.0]) if R_body is None else _as_quaternion_wxyz(R_body)
        guess = self.q_ik_nominal if q_guess is None else np.asarray(q_guess, dtype=float)
        if float(quat @ guess[0:4]) < 0.0:
            quat = -quat  # same rotation, nearest the guess
        fallback = False
        if p.solver == "newton":
            newton = self._solve_newton(target, quat, guess)
            if newton is not None:
                q_ik, steps, (e_com, e_pos, e_ang, e_waist) = newton
                ok = (
                    e_com <= p.check_com_tol
                    and e_pos <= p.check_foot_position_tol
                    and e_ang <= p.check_foot_angle_tol
                )
                if ok:
                    wall = time.perf_counter() - t0
                    return ComIkResult(
                        success=True,
                        q_ik=q_ik,
                        link_map=self.link_map,
                        solution_result="kSolutionFound",
                        snopt_info=-1,
                        com_error=e_com,
                        foot_position_error=e_pos,
                        foot_angle_error=e_ang,
                        waist_angle_error=e_waist,
                        wall_time=wall,
                        solver_time=wall,
                        solver="newton",
                        iterations=steps,
                    )
            fallback = True
        eps = p.waist_quaternion_tol
        self._com_box.evaluator().set_bounds(target, target)
        self._quat_box.evaluator().set_bounds(quat - eps, quat + eps)
        x0 = np.concatenate([guess, target])
        result = self._solver.Solve(self.prog, x0, self._options)
        wall = time.perf_counter() - t0
        q_ik = result.GetSolution(self.q_var)
        details = result.get_solver_details()
        ok = bool(result.is_success()) and bool(np.all(np.isfinite(q_ik)))
        if np.all(np.isfinite(q_ik)):
            errs = self.errors(q_ik, target, quat)
        else:
            errs = (math.inf,) * 4
        e_com, e_pos, e_ang, e_waist = errs
        ok = ok and (
            e_com <= p.check_com_tol
            and e_pos <= p.check_foot_position_tol
            and e_ang <= p.check_foot_angle_tol
            and e_waist <= p.waist_angle_bound + 1e-7
        )
        return ComIkResult(
            success=ok,
            q_ik=q_ik,
            link_map=self.link_map,
            solution_result=result.get_solution_result().name,
            snopt_info=int(details.info),
            com_error=e_com,
            foot_position_error=e_pos,
            foot_angle_error=e_ang,
            waist_angle_error=e_waist,
            wall_time=wall,
            solver_time=float(details.solve_time),
            fallback=fallback,
        )


def solve_com_posture(
    p_BCom=None, R_body=None, *, params: ComIkParams | None = None, posture=None
) -> np.ndarray:
    """Link-side posture (23, ``JOINT_NAMES``) [rad] with the COM at ``p_BCom`` in B.

    Both feet at their stance poses in ``B``, the waist (pelvis) at ``R_body`` in B, the upper
    body at ``posture`` (default nominal).  Builds a :class:`ComIkProgram` and solves once from
    the nominal posture.

    Args:
        p_BCom: COM target in B [m]; default the nominal posture's COM.
        R_body: pelvis orientation in B (quaternion wxyz, RotationMatrix or Quaternion);
            identity if None.
        params: :class:`ComIkParams`.
        posture: upper-body posture to keep (23) [rad].

    Raises:
        RuntimeError: the target is out of reach (or the solution misses a check tolerance).
    """
    program = ComIkProgram(params, posture)
    target = program.p_BCom_nominal if p_BCom is None else p_BCom
    result = program.solve(target, R_body)
    if not result.success:
        raise RuntimeError(
            f"solve_com_posture: no solution for p_BCom = {np.asarray(target)} m "
            f"({result.solution_result}, SNOPT info {result.snopt_info}, COM error "
            f"{result.com_error:.3g} m)"
        )
    return result.q


class ComInverseKinematics(LeafSystem):
    r"""Joint references that put the COM at ``p_BCom_d`` and the waist at ``R_body``, in B.

    .. pydrake_system::

        name: ComInverseKinematics
        input_ports:
        - p_BCom_d
        - R_body
        output_ports:
        - desired_state
        - q_d
        - ik_failures

    Input ports:

    - ``p_BCom_d`` (3): COM reference ``[x_d, y_d, z_d]`` in B [m], eq. (15) (from
      :class:`~slopebal_drake.systems.DiscreteAdmittance`).  It is the COM of the *whole* robot
      model (all bodies, feet included), as the admittance's ``m``, ``l`` describe the whole robot
      as one pendulum about B's origin.
    - ``R_body`` (4): waist (pelvis link) orientation in B, quaternion ``[w, x, y, z]`` (from
      :class:`~slopebal_drake.systems.AttitudeCompensator`, eqs. 24, 25); normalised here, a
      zero quaternion counts as a failed tick; identity if the port is not connected.

    Output ports (the discrete state: no direct feedthrough, one period of delay):

    - ``desired_state`` (2n): ``[q_d; v_d]`` [rad, rad/s] in the order of
      ``actuated_joint_names`` (the simulation plant's desired-state port layout, each half in
      JointActuatorIndex order); for a series-elastic joint the value is the motor-side target,
      equal to the link-side angle (the spring deflects under load).
    - ``q_d`` (23): link-side joint references in ``JOINT_NAMES`` order [rad].
    - ``ik_failures`` (1): number of failed ticks so far [-].  This block has no ``fault`` /
      ``fault_count`` ports: a tick with a non-finite ``p_BCom_d``, a non-finite or zero
      ``R_body``, or a failed solve counts here instead (and holds ``q_d``, see below).

    Every ``params.T`` (from t = 0) the update solves :class:`ComIkProgram` warm-started from the
    state's last good solution: both feet at their stance poses in B (flat, soles on B's x-y
    plane, ankles at ``y = +-0.0726`` m), the COM at ``p_BCom_d``, the pelvis quaternion within
    ``params.waist_quaternion_tol`` of ``R_body`` (angle error <= ``params.waist_angle_bound``),
    waist and arm joints locked at the nominal posture.  A solve that does not converge, or whose
    forward kinematics misses a ``check_*`` tolerance, is never sent: the previous ``q_d`` is held
    exactly, ``v_d`` is set to zero and ``ik_failures`` is incremented.  The same happens, without
    a solve (and without a timing record), on a tick whose inputs are invalid.

    Equations: none numbered in the paper (it refers to its reference [14] for the COM IK); the
    block solves ``COM(q) = p_BCom_d``, ``R_B,pelvis(q) = R_body``, ``X_B,foot(q) = X_BS``
    (both feet) for the leg joints and the pelvis position.

    Decisions:

    - ``v_d`` is the backward difference ``(q_d(i) - q_d(i-1)) / T`` (``params.velocity =
      "backward_difference"``, default; zero on a held tick) so that the motor PD's damping acts
      on the tracking error and not against the commanded motion; ``"zero"`` outputs zeros;
      ``"lowpass"`` filters the difference (``velocity_cutoff_hz``), so that the damping still
      follows slow commanded motion but not the fast changes of ``q_d`` the F/T feedback
      makes (the difference is a high-pass on the way to the joints' dampers, and it is what
      costs the closed loop's delay margins: ``docs/stability.md``).
    - The waist orientation is a box on the pelvis quaternion, not an ``OrientationConstraint``:
      the pelvis is the floating base, so the box is linear, updated in place, and exact
      (measured: waist error 2e-3 deg at tol 1e-5 vs 0.09 deg for an ``OrientationConstraint``
      with a 1e-3 rad bound re-added each tick, which also took 20 % longer).
    - State (one group): ``[q_ik (30), v_d (23), failures (1)]``, ``q_ik`` being the IK plant's
      positions (pelvis pose in B, joints); its default is the nominal posture with the feet at
      their stance poses.  Set it with :meth:`set_initial_state` or :meth:`initialize_at`.

    Timing (per-solve wall time of every update, all contexts, since construction or
    :meth:`reset_stats`) is kept in :attr:`solve_wall_times` and :attr:`solve_solver_times` and
    summarised by :meth:`timing_stats`, with the Newton steps per solve in
    :attr:`solve_iterations` (-1 for a SNOPT solve) and the SNOPT fallbacks in
    :attr:`solve_fallbacks`.  SNOPT's iteration counts are not exposed by pydrake
    (``SnoptSolverDetails`` has ``info``, ``solve_time``, ``F``, ``Fmul``, ``xmul`` only).

    Measured on the 2-core machine, 4000 COM / waist references recorded from Experiment II
    (point contact) replayed warm-started, no fallback: Newton (default) median 0.08 ms, p99
    0.2 ms, max 0.6 ms per solve, 1 step for 84 % of the solves, worst errors COM 1.0e-6 m,
    feet 1.0e-6 m and 1.0e-6 rad; SNOPT only (``solver="snopt"``) median 1.7 ms, p99 2.3 ms,
    max 3.9 ms, worst errors COM 2.0e-6 m, feet 1.0e-6 m and 8.8e-6 rad.

    Args:
        actuated_joint_names: link-side joint names in the simulation plant's actuator order
            (e.g. ``model.actuated_joint_names(plant, robot)``); default ``JOINT_NAMES``.
        params: :class:`ComIkParams`.
        posture: posture (23) [rad] locking the upper body and giving the initial state;
            default nominal.
    """

    def __init__(
        self,
        actuated_joint_names: Sequence[str] | None = None,
        params: ComIkParams | None = None,
        posture: Sequence[float] | None = None,
    ):
        super().__init__()
        self.params = ComIkParams() if params is None else params
        if not isinstance(self.params, ComIkParams):
            raise TypeError("params must be a ComIkParams")
        names = list(m.JOINT_NAMES if actuated_joint_names is None else actuated_joint_names)
        unknown = [n for n in names if n not in m.JOINT_NAMES]
        if unknown or len(set(names)) != len(names):
            raise ValueError(
                f"actuated_joint_names must be distinct link-side joint names from JOINT_NAMES "
                f"(unknown: {unknown})"
            )
        self.actuated_joint_names = tuple(names)
        self._perm = np.array([m.JOINT_NAMES.index(n) for n in names], dtype=int)
        self.program = ComIkProgram(self.params, posture)
        nq = self.program.num_positions
        self._nq = nq
        self._sq = self.program.link_map.Sq  # link-side q = Sq @ q_ik

        # State x = [q_ik (nq), v_d (23), failures (1)] -> outputs, as constant matrices.
        nx = nq + m.NUM_JOINTS + 1
        self._q_d_map = np.zeros((m.NUM_JOINTS, nx))
        self._q_d_map[:, :nq] = self._sq
        self._desired_map = np.zeros((2 * len(names), nx))
        self._desired_map[: len(names)] = self._q_d_map[self._perm]
        self._desired_map[len(names) :, nq : nq + m.NUM_JOINTS] = np.eye(m.NUM_JOINTS)[self._perm]
        # For the rigid IK plant both maps are selections: outputs by indexing (no product).
        self._q_d_select = _selection(self._q_d_map)
        self._desired_select = _selection(self._desired_map)
        self._sq_select = _selection(self._sq)
        # The "lowpass" v_d's pole a = exp(-2 pi f_c T), once (not on every tick).
        self._v_pole = math.exp(-2.0 * math.pi * self.params.velocity_cutoff_hz * self.params.T)
        self._p_BCom_d = self.DeclareVectorInputPort("p_BCom_d", 3)
        self._R_body = self.DeclareVectorInputPort("R_body", 4)
        x0 = np.concatenate([self.program.q_ik_nominal, np.zeros(m.NUM_JOINTS), [0.0]])
        self._state_index = self.DeclareDiscreteState(x0)
        self.DeclarePeriodicDiscreteUpdateEvent(self.params.T, 0.0, self._update)
        state = {self.xd_ticket()}
        n = len(names)
        self._desired_state = self.DeclareVectorOutputPort(
            "desired_state", 2 * n, self._calc_desired_state, prerequisites_of_calc=state
        )
        self._q_d = self.DeclareVectorOutputPort(
            "q_d", m.NUM_JOINTS, self._calc_q_d, prerequisites_of_calc=state
        )
        self._failures = self.DeclareVectorOutputPort(
            "ik_failures", 1, self._calc_failures, prerequisites_of_calc=state
        )
        self.reset_stats()

    # ---- ports ----------------------------------------------------------------------------
    def get_p_BCom_d_input_port(self):
        return self._p_BCom_d

    def get_R_body_input_port(self):
        return self._R_body

    def get_desired_state_output_port(self):
        return self._desired_state

    def get_q_d_output_port(self):
        return self._q_d

    def get_ik_failures_output_port(self):
        return self._failures

    # ---- state ----------------------------------------------------------------------------
    @property
    def p_BCom_nominal(self) -> np.ndarray:
        """COM of the nominal (initial) posture in B [m]."""
        return self.program.p_BCom_nominal

    def _split(self, x):
        nq, n = self._nq, m.NUM_JOINTS
        return x[:nq], x[nq : nq + n], x[nq + n]

    def q_ik(self, context) -> np.ndarray:
        """The state's last good IK positions (pelvis pose in B, joints)."""
        return self._split(context.get_discrete_state(self._state_index).get_value())[0].copy()

    def set_initial_state(self, context, q=None, *, q_ik=None, failures: float = 0.0) -> None:
        """Set the state to a posture, with zero ``v_d``.

        Args:
            context: this system's context.
            q: link-side posture (23) [rad] whose feet are flat and coplanar; the pelvis is
                placed so that the feet are at their stance poses in B.  Default nominal.
            q_ik: alternatively, the IK positions directly (``num_positions``).
            failures: initial failure count.
        """
        if q_ik is None:
            q_ik = (
                self.program.q_ik_nominal
                if q is None
                else self.program.q_ik_from_posture(np.asarray(q, dtype=float))
            )
        q_ik = np.asarray(q_ik, dtype=float).reshape(self._nq)
        x = np.concatenate([q_ik, np.zeros(m.NUM_JOINTS), [float(failures)]])
        context.SetDiscreteState(self._state_index, x)

    def initialize_at(self, context, p_BCom_d, R_body=None) -> ComIkResult:
        """Solve for ``p_BCom_d`` (3, B) [m] and ``R_body`` and make it the state.

        Raises:
            RuntimeError: if the target is out of reach.
        """
        result = self.program.solve(p_BCom_d, R_body, self.program.q_ik_nominal)
        if not result.success:
            raise RuntimeError(
                f"ComInverseKinematics.initialize_at: no solution for p_BCom_d = "
                f"{np.asarray(p_BCom_d)} m ({result.solution_result})"
            )
        self.set_initial_state(context, q_ik=result.q_ik)
        return result

    # ---- timing ---------------------------------------------------------------------------
    def reset_stats(self) -> None:
        """Clear the per-solve records."""
        self.solve_wall_times: list[float] = []  # [s], wall time per solve (update ticks)
        self.solve_solver_times: list[float] = []  # [s], SNOPT's solve_time per solve
        self.solve_success: list[bool] = []
        self.solve_iterations: list[int] = []  # Newton steps per solve (-1: SNOPT solved it)
        self.solve_fallbacks = 0  # solves where Newton failed and SNOPT ran
        self.last_result: ComIkResult | None = None

    def timing_stats(self) -> dict[str, float]:
        """Summary of the recorded solves: counts and wall/SNOPT times [s]."""
        wall = np.asarray(self.solve_wall_times)
        snopt = np.asarray(self.solve_solver_times)
        stats = {
            "n_solves": float(wall.size),
            "n_failed": float(wall.size - sum(self.solve_success)),
            "n_fallbacks": float(self.solve_fallbacks),
        }
        steps = np.asarray([k for k in self.solve_iterations if k >= 0])
        if steps.size:
            stats["newton_steps_median"] = float(np.median(steps))
            stats["newton_steps_max"] = float(steps.max())
        for key, arr in (("wall", wall), ("snopt", snopt)):
            if arr.size:
                stats[f"{key}_median"] = float(np.median(arr))
                stats[f"{key}_p99"] = float(np.percentile(arr, 99))
                stats[f"{key}_max"] = float(arr.max())
        return stats

    # ---- update and outputs ---------------------------------------------------------------
    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state_index).get_value()
        q_prev, v_prev, failures = self._split(x)
        p_BCom_d = self._p_BCom_d.Eval(context)
        try:
            quat = (
                _as_quaternion_wxyz(self._R_body.Eval(context))
                if self._R_body.HasValue(context)
                else np.array([1.0, 0.0, 0.0, 0.0])
            )
        except ValueError:
            quat = None
        ok = False
        if quat is not None and math.isfinite(sum(p_BCom_d.tolist())):
            result = self.program.solve(p_BCom_d, quat, q_prev)
            self.last_result = result
            self.solve_wall_times.append(result.wall_time)
            self.solve_solver_times.append(result.solver_time)
            self.solve_success.append(result.success)
            self.solve_iterations.append(result.iterations)
            self.solve_fallbacks += result.fallback
            ok = result.success
        if ok:
            q_new = result.q_ik
            mode = self.params.velocity
            if mode != "zero" and self._sq_select is not None:
                v_d = (q_new[self._sq_select] - q_prev[self._sq_select]) / self.params.T
            elif mode != "zero":
                v_d = (self._sq @ q_new - self._sq @ q_prev) / self.params.T
            else:
                v_d = np.zeros(m.NUM_JOINTS)
            if mode == "lowpass":
                v_d = self._v_pole * v_prev + (1.0 - self._v_pole) * v_d
            x_new = np.concatenate([q_new, v_d, [failures]])
        else:
            x_new = np.concatenate([q_prev, np.zeros(m.NUM_JOINTS), [failures + 1.0]])
        discrete_state.get_mutable_vector(self._state_index).set_value(x_new)

    def _calc_desired_state(self, context, output):
        # [q_d[perm]; v_d[perm]] = D x, q_d = Sq q_ik (see __init__).
        x = context.get_discrete_state(self._state_index).get_value()
        if self._desired_select is not None:
            output.SetFromVector(x[self._desired_select])
        else:
            output.SetFromVector(self._desired_map @ x)

    def _calc_q_d(self, context, output):
        x = context.get_discrete_state(self._state_index).get_value()
        if self._q_d_select is not None:
            output.SetFromVector(x[self._q_d_select])
        else:
            output.SetFromVector(self._q_d_map @ x)

    def _calc_failures(self, context, output):
        _, _, failures = self._split(context.get_discrete_state(self._state_index).get_value())
        output.SetFromVector([failures])

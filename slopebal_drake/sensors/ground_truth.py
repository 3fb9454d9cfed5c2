"""Ground truth for evaluation only: board angles, base frame, COM, contact COP, pelvis pose.

The controller never reads these ports.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import BasicVector, LeafSystem

from slopebal_drake.robot import model as m
from slopebal_drake.robot.board import BOARD_BODY, BOARD_JOINTS

# Layout of the ``summary`` output port (all [m], [rad] or [N]).
SUMMARY_FIELDS: tuple[str, ...] = (
    "board_roll",
    "board_pitch",
    "alpha_x",
    "alpha_y",
    "com_W_x",
    "com_W_y",
    "com_W_z",
    "com_B_x",
    "com_B_y",
    "com_B_z",
    "cop_B_x",
    "cop_B_y",
    "contact_fz_B",
    "pelvis_x",
    "pelvis_y",
    "pelvis_z",
    "pelvis_tilt",
    "l_foot_board_x",
    "l_foot_board_y",
    "l_foot_board_z",
    "r_foot_board_x",
    "r_foot_board_y",
    "r_foot_board_z",
)
"""Names of the ``summary`` vector's entries, in order."""
SUMMARY_INDEX = {name: i for i, name in enumerate(SUMMARY_FIELDS)}


def _soles_in_board(X_BoardW, feet) -> np.ndarray:
    """The sole points under the foot frames (``model.P_FOOT_SOLE``) of the poses ``feet``
    (``X_WFoot``, left then right), in the board frame, concatenated (6) [m]."""
    return np.concatenate([X_BoardW.multiply(X_WF.multiply(m.P_FOOT_SOLE)) for X_WF in feet])


def _cross(a, b) -> np.ndarray:
    """3-vector cross product (numpy's np.cross costs ~50 us per call)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def inclination_from_base(R_WB) -> np.ndarray:
    """Terrain inclination ``[alpha_x, alpha_y]`` [rad] of ``B`` (eq. 19, errata applied).

    ``alpha_x = atan2(-k_b(y), k_b(z))``, ``alpha_y = atan2(k_b(x), k_b(z))`` with ``k_b`` the
    z axis of ``B`` in ``W``.
    """
    k = np.asarray(R_WB.matrix() if hasattr(R_WB, "matrix") else R_WB)[:, 2]
    return np.array([math.atan2(-k[1], k[2]), math.atan2(k[0], k[2])])


def cop_from_wrench_about_base(tau_B, f_B) -> np.ndarray:
    """COP ``[x, y]`` [m] in ``B`` from a moment about B's origin and a force, both in ``B``.

    ``x_cop = -tau_y / f_z``, ``y_cop = tau_x / f_z`` (docs/design.md).
    """
    return np.array([-tau_B[1] / f_B[2], tau_B[0] / f_B[2]])


class GroundTruth(LeafSystem):
    """Evaluation-only truth about the robot on the board.

    .. pydrake_system::

        name: GroundTruth
        input_ports:
        - plant_state
        - contact_results
        output_ports:
        - board_angles
        - alpha
        - X_WB
        - com_W
        - com_B
        - cop_B
        - contact_force_B
        - pelvis_pose
        - pelvis_height
        - pelvis_tilt
        - foot_positions_board
        - summary

    Inputs:
        ``plant_state``: the plant's full state port ``[q; v]``.
        ``contact_results``: the plant's ContactResults port.

    Outputs:
        ``board_angles`` (2): board joint angles ``[roll, pitch]`` [rad].
        ``alpha`` (2): true inclination of ``B`` (eq. 19) [rad].
        ``X_WB`` (RigidTransform): true base frame from the actual foot poses
        (:func:`~model.base_frame_from_feet`).
        ``com_W`` (3), ``com_B`` (3): robot COM in ``W`` and in ``B`` [m].
        ``cop_B`` (2): COP of the board-on-feet contact forces in ``B`` [m]; NaN while the
        contact force along B's z is <= 1e-6 N (no contact).
        ``contact_force_B`` (3): total contact force on the feet, in ``B`` [N].
        ``pelvis_pose`` (RigidTransform): ``X_WPelvis``.
        ``pelvis_height`` (1): pelvis origin height in ``W`` [m].
        ``pelvis_tilt`` (1): angle between the pelvis z axis and ``W``'s z axis [rad].
        ``foot_positions_board`` (6): left, right sole points (on the sole plane, under the
        foot (F/T) frames' origins: ``model.P_FOOT_SOLE``) in the board frame [m]; z = 0 while
        a foot stands flat on the board, and a foot that tips about a sole edge moves its
        point only to second order in the tilt.
        ``summary`` (23), see :data:`SUMMARY_FIELDS`: ``board_angles`` (2), ``alpha`` (2),
        ``com_W`` (3), ``com_B`` (3), ``cop_B`` (2), the contact force's z component in B
        (1) [N], the pelvis origin in W (3) [m], ``pelvis_tilt`` (1),
        ``foot_positions_board`` (6).

    Args:
        plant: finalized MultibodyPlant.
        scene_graph: its SceneGraph (to map contact geometries to bodies).
        robot: robot model instance.
        board: board model instance.
    """

    def __init__(self, plant, scene_graph, robot, board):
        super().__init__()
        self._plant = plant
        self._robot = robot
        self._ctx = plant.CreateDefaultContext()
        self._last_x = None
        self._feet = [plant.GetBodyByName(n, robot) for n in m.FOOT_BODIES]
        self._foot_indices = {int(b.index()) for b in self._feet}
        self._pelvis = plant.GetBodyByName(m.PELVIS_BODY, robot)
        self._board_body = plant.GetBodyByName(BOARD_BODY, board)
        self._board_joints = [plant.GetJointByName(n, board) for n in BOARD_JOINTS]
        inspector = scene_graph.model_inspector()
        self._geometry_is_foot = {}
        for body in self._feet:
            for gid in plant.GetCollisionGeometriesForBody(body):
                self._geometry_is_foot[gid] = True
        self._inspector = inspector
        nx = plant.num_multibody_states()
        self._x = self.DeclareVectorInputPort("plant_state", nx)
        self._cr = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults())
        )
        # Every output is a function of the two inputs only (not of time or other state).
        inputs = {self._x.ticket(), self._cr.ticket()}

        def vec(name, model, calc):
            return self.DeclareVectorOutputPort(name, model, calc, prerequisites_of_calc=inputs)

        vec("board_angles", BasicVector(2), lambda c, o: o.SetFromVector(self._board_angles(c)))
        vec("alpha", BasicVector(2), lambda c, o: o.SetFromVector(self._alpha(c)))
        self.DeclareAbstractOutputPort(
            "X_WB",
            lambda: AbstractValue.Make(RigidTransform()),
            lambda c, o: o.set_value(self._X_WB(c)),
            prerequisites_of_calc=inputs,
        )
        vec("com_W", BasicVector(3), lambda c, o: o.SetFromVector(self._com_W(c)))
        vec("com_B", BasicVector(3), lambda c, o: o.SetFromVector(self._com_B(c)))
        vec("cop_B", BasicVector(2), lambda c, o: o.SetFromVector(self._cop(c)[0]))
        vec("contact_force_B", BasicVector(3), lambda c, o: o.SetFromVector(self._cop(c)[1]))
        self.DeclareAbstractOutputPort(
            "pelvis_pose",
            lambda: AbstractValue.Make(RigidTransform()),
            lambda c, o: o.set_value(self._pose(c, self._pelvis)),
            prerequisites_of_calc=inputs,
        )
        vec(
            "pelvis_height",
            BasicVector(1),
            lambda c, o: o.SetFromVector([self._pose(c, self._pelvis).translation()[2]]),
        )
        vec("pelvis_tilt", BasicVector(1), lambda c, o: o.SetFromVector([self._tilt(c)]))
        vec(
            "foot_positions_board",
            BasicVector(6),
            lambda c, o: o.SetFromVector(self._feet_in_board(c)),
        )
        vec("summary", BasicVector(len(SUMMARY_FIELDS)), self._summary)

    # -- kinematics on the private context --------------------------------------------------
    def _sync(self, context):
        x = self._x.Eval(context)
        if self._last_x is not None and np.array_equal(x, self._last_x):
            return  # keep the private context's kinematics cache
        self._plant.SetPositionsAndVelocities(self._ctx, x)
        self._last_x = np.array(x)

    def _pose(self, context, body) -> RigidTransform:
        self._sync(context)
        return self._plant.EvalBodyPoseInWorld(self._ctx, body)

    def _board_angles(self, context) -> np.ndarray:
        self._sync(context)
        return np.array([j.get_angle(self._ctx) for j in self._board_joints])

    def _X_WB(self, context) -> RigidTransform:
        self._sync(context)
        X = [self._plant.EvalBodyPoseInWorld(self._ctx, b) for b in self._feet]
        return m.base_frame_from_feet(*X)

    def _alpha(self, context) -> np.ndarray:
        return inclination_from_base(self._X_WB(context).rotation())

    def _com_W(self, context) -> np.ndarray:
        self._sync(context)
        return self._plant.CalcCenterOfMassPositionInWorld(self._ctx, [self._robot])

    def _com_B(self, context) -> np.ndarray:
        return self._X_WB(context).inverse().multiply(self._com_W(context))

    def _tilt(self, context) -> float:
        z = self._pose(context, self._pelvis).rotation().matrix()[:, 2]
        return float(math.acos(min(1.0, max(-1.0, z[2]))))

    def _feet_in_board(self, context) -> np.ndarray:
        self._sync(context)
        plant, ctx = self._plant, self._ctx
        return _soles_in_board(plant.EvalBodyPoseInWorld(ctx, self._board_body).inverse(),
                               [plant.EvalBodyPoseInWorld(ctx, b) for b in self._feet])

    def contact_wrench_W(self, context):
        """Total contact force on the feet and its moment about ``W``'s origin, in ``W``.

        Returns:
            (f_W (3) [N], tau_W (3) [N m]).
        """
        results = self._cr.Eval(context)
        feet = self._foot_indices
        forces, points, moments = [], [], []
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a = int(info.bodyA_index()) in feet
            b = int(info.bodyB_index()) in feet
            if a == b:
                continue
            forces.append(info.contact_force() if b else -info.contact_force())  # on the foot
            points.append(info.contact_point())
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            a = surface.id_M() in self._geometry_is_foot
            b = surface.id_N() in self._geometry_is_foot
            if a == b:
                continue
            F = info.F_Ac_W()  # on the body of geometry M, at the centroid
            sign = 1.0 if a else -1.0
            forces.append(sign * F.translational())
            moments.append(sign * F.rotational())
            points.append(surface.centroid())
        if not forces:
            return np.zeros(3), np.zeros(3)
        Fs, Ps = np.array(forces), np.array(points)  # (n, 3) each
        f = Fs.sum(axis=0)
        tau = np.array([  # sum of p x f
            float(Ps[:, 1] @ Fs[:, 2] - Ps[:, 2] @ Fs[:, 1]),
            float(Ps[:, 2] @ Fs[:, 0] - Ps[:, 0] @ Fs[:, 2]),
            float(Ps[:, 0] @ Fs[:, 1] - Ps[:, 1] @ Fs[:, 0]),
        ])
        if moments:
            tau += np.sum(moments, axis=0)
        return f, tau

    def _cop(self, context, X_WB=None):
        f_W, tau_W = self.contact_wrench_W(context)
        X_WB = self._X_WB(context) if X_WB is None else X_WB
        p = X_WB.translation()
        R_BW = X_WB.rotation().inverse()
        tau_B = R_BW.multiply(tau_W - _cross(p, f_W))
        f_B = R_BW.multiply(f_W)
        if f_B[2] <= 1e-6:
            return np.full(2, np.nan), f_B
        return cop_from_wrench_about_base(tau_B, f_B), f_B

    def _summary(self, context, output):
        # Every quantity from one synchronisation of the private context (the same numbers as
        # the individual ports).
        self._sync(context)
        plant, ctx = self._plant, self._ctx
        X_WL, X_WR = (plant.EvalBodyPoseInWorld(ctx, b) for b in self._feet)
        X_WB = m.base_frame_from_feet(X_WL, X_WR)
        com_W = plant.CalcCenterOfMassPositionInWorld(ctx, [self._robot])
        cop, f_B = self._cop(context, X_WB)
        X_WP = plant.EvalBodyPoseInWorld(ctx, self._pelvis)
        z_P = X_WP.rotation().matrix()[2, 2]
        X_BoardW = plant.EvalBodyPoseInWorld(ctx, self._board_body).inverse()
        out = np.concatenate(
            [
                [j.get_angle(ctx) for j in self._board_joints],
                inclination_from_base(X_WB.rotation()),
                com_W,
                X_WB.inverse().multiply(com_W),
                cop,
                [f_B[2]],
                X_WP.translation(),
                [math.acos(min(1.0, max(-1.0, z_P)))],
                _soles_in_board(X_BoardW, (X_WL, X_WR)),
            ]
        )
        output.SetFromVector(out)

"""The COMAN-like robot standing on the actuated tilting board: one MultibodyPlant + SceneGraph.

:func:`build_robot_on_board` adds the plant (discrete, SAP, 1 ms by default), the robot
(series-elastic or rigid URDF), the board and its
:class:`~slopebal_drake.robot.board.BoardProfileSource`, selects the contact model and sets
the default pose so that the robot stands on the board with its soles on the surface and its
base frame ``B`` at the world origin.

Contact selection. Each foot carries both collision models (see
:mod:`slopebal_drake.robot.urdf_writer`). ``contact="point"`` uses compliant point contact and
filters the foot pads out of all collisions; ``contact="hydroelastic"`` uses
``hydroelastic_with_fallback`` and filters the sole-corner spheres out, so the compliant pads
meet the rigid-hydroelastic board.

The robot's desired-state input port (``[qd; vd]`` in JointActuatorIndex order, see
:func:`slopebal_drake.robot.model.actuated_joint_names`) is left for the caller to connect:
:func:`add_posture_hold` connects a posture source.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, Role
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import BasicVector, LeafSystem

from slopebal_drake.robot import model as m
from slopebal_drake.robot.board import (
    BoardParams,
    BoardProfile,
    BoardProfileSource,
    add_board,
    board_rotation,
    evaluate_profile,
)

CONTACT_MODELS = ("point", "hydroelastic")


@dataclass(frozen=True)
class PlantConfig:
    """Options of :func:`build_robot_on_board`.

    Attributes:
        variant: robot model, "series_elastic" or "rigid".
        contact: "point" (sole-corner spheres) or "hydroelastic" (compliant foot pads).
        time_step: plant period [s].
        discrete_contact_approximation: Drake approximation, "sap" by default.
        board: board parameters.
        board_profile: commanded board motion; its value at t = 0 is the initial board angle.
        posture: link-side joint angles (23, JOINT_NAMES order) [rad] of the default pose;
            None: :func:`~model.nominal_posture` on a level start, else
            :func:`~model.upright_stance_posture` for the initial board angles.
        use_sampled_output_ports: MultibodyPlantConfig option (see drake notes §2, §6).
        settle_time: [s] if > 0, the default robot state is the static equilibrium found by
            simulating the posture hold for this long on the static initial board with extra
            spring damping (:func:`settled_robot_positions`; series-elastic variant only, with
            point contact); the robot then starts with its springs already deflected instead
            of swaying. 0 disables it.
        spring_scale: multipliers of the series-elastic springs' stiffness per joint group
            (:class:`~model.SpringScale`; the data sheet's by default). Only the
            series-elastic variant has springs.
    """

    variant: str = "series_elastic"
    contact: str = "point"
    time_step: float = 1e-3
    discrete_contact_approximation: str = "sap"
    board: BoardParams = field(default_factory=BoardParams)
    board_profile: BoardProfile = field(default_factory=BoardProfile.flat)
    posture: tuple[float, ...] | None = None
    use_sampled_output_ports: bool = True
    settle_time: float = 2.0
    spring_scale: m.SpringScale = m.SpringScale()

    def __post_init__(self):
        if self.posture is not None:  # hashable, so settled states can be cached per config
            object.__setattr__(self, "posture", tuple(float(x) for x in self.posture))
        if self.variant not in m.VARIANTS:
            raise ValueError(f"variant must be one of {m.VARIANTS}, got {self.variant!r}")
        if self.contact not in CONTACT_MODELS:
            raise ValueError(f"contact must be one of {CONTACT_MODELS}, got {self.contact!r}")
        if not self.time_step > 0.0:
            raise ValueError(f"time_step must be > 0, got {self.time_step}")
        if self.posture is not None and len(self.posture) != m.NUM_JOINTS:
            raise ValueError(f"posture must have {m.NUM_JOINTS} angles, got {len(self.posture)}")
        if self.variant != "series_elastic" and not self.spring_scale.is_nominal():
            raise ValueError(f"spring_scale applies to the series-elastic robot; the "
                             f"{self.variant} variant has no springs")


@dataclass
class RobotOnBoard:
    """Handles returned by :func:`build_robot_on_board`.

    Attributes:
        plant: the MultibodyPlant (finalized).
        scene_graph: its SceneGraph.
        robot: robot ModelInstanceIndex.
        board: board ModelInstanceIndex.
        board_source: the BoardProfileSource driving the board.
        link_map: :class:`~model.LinkSideMap` of the robot.
        posture: default link-side posture (23,) [rad].
        config: the PlantConfig used.
        springs: the RevoluteSpring elements (empty for the rigid variant).
    """

    plant: object
    scene_graph: object
    robot: object
    board: object
    board_source: BoardProfileSource
    link_map: m.LinkSideMap
    posture: np.ndarray
    config: PlantConfig
    springs: list

    def mass_above_sensors(self, context=None) -> float:
        """Mass of the robot above the two F/T sensors [kg] (total minus both sole plates)."""
        plant = self.plant
        total = sum(plant.get_body(b).default_mass() for b in plant.GetBodyIndices(self.robot))
        below = sum(plant.GetBodyByName(n, self.robot).default_mass() for n in m.FOOT_BODIES)
        return float(total - below)

    def robot_mass(self) -> float:
        """Total robot mass [kg]."""
        return float(
            sum(
                self.plant.get_body(b).default_mass() for b in self.plant.GetBodyIndices(self.robot)
            )
        )


def _collision_ids(plant, scene_graph, robot, names: tuple[str, ...]):
    inspector = scene_graph.model_inspector()
    out = []
    for body_name in m.FOOT_BODIES:
        body = plant.GetBodyByName(body_name, robot)
        for gid in plant.GetCollisionGeometriesForBody(body):
            if any(key in inspector.GetName(gid) for key in names):
                out.append(gid)
    return out


def _select_contact(plant, scene_graph, robot, contact: str) -> None:
    """Filter the unused foot collision geometry out of every collision pair."""
    drop = ("foot_pad",) if contact == "point" else ("sole_corner",)
    dropped = _collision_ids(plant, scene_graph, robot, drop)
    inspector = scene_graph.model_inspector()
    everything = inspector.GetGeometryIds(
        GeometrySet(inspector.GetAllGeometryIds()), Role.kProximity
    )
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeBetween(
            GeometrySet(dropped), GeometrySet(list(everything))
        )
    )


def build_robot_on_board(
    builder, config: PlantConfig = PlantConfig(), *, prefinalize_callback=None
) -> RobotOnBoard:
    """Add the robot-on-board plant, its SceneGraph and the board drive to ``builder``.

    Args:
        builder: a DiagramBuilder.
        config: options.
        prefinalize_callback: called as ``f(plant, robot_instance)`` after the robot and the
            board are added and before ``Finalize``, to add an experiment's extra bodies.

    Returns:
        :class:`RobotOnBoard` handles. The robot's desired-state input is not connected.
    """
    mbp_config = MultibodyPlantConfig(
        time_step=config.time_step,
        discrete_contact_approximation=config.discrete_contact_approximation,
        contact_model="point" if config.contact == "point" else "hydroelastic_with_fallback",
        use_sampled_output_ports=config.use_sampled_output_ports,
    )
    plant, scene_graph = AddMultibodyPlant(mbp_config, builder)
    robot = m.add_robot(plant, config.variant, add_springs=False)
    springs = m.add_series_elastic_springs(plant, robot, config.spring_scale)
    alpha0 = evaluate_profile(config.board_profile, 0.0)[:2]
    board = add_board(plant, config.board, initial_angles=tuple(alpha0))
    if prefinalize_callback is not None:
        prefinalize_callback(plant, robot)
    plant.Finalize()
    _select_contact(plant, scene_graph, robot, config.contact)

    if config.posture is not None:
        posture = np.asarray(config.posture, dtype=float)
    else:
        posture = m.upright_stance_posture(float(alpha0[0]), float(alpha0[1]))
    set_default_stance(plant, robot, posture, alpha0)
    if config.settle_time > 0.0 and config.variant == "series_elastic":
        plant.SetDefaultPositions(robot, settled_robot_positions(config))

    source = builder.AddNamedSystem("board_profile", BoardProfileSource(config.board_profile))
    builder.Connect(source.get_output_port(), plant.get_desired_state_input_port(board))
    return RobotOnBoard(
        plant=plant,
        scene_graph=scene_graph,
        robot=robot,
        board=board,
        board_source=source,
        link_map=m.LinkSideMap(plant, robot),
        posture=posture,
        config=config,
        springs=springs,
    )


SETTLE_SPRING_DAMPING = 30.0  # [N m s/rad], spring damping while settling


@functools.lru_cache(maxsize=32)
def _settled(config: PlantConfig) -> tuple[float, ...]:
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    alpha0 = evaluate_profile(config.board_profile, 0.0)[:2]
    # Point contact settles 3-4x faster; the springs' equilibrium is the same to ~1e-5 rad.
    static = dataclasses.replace(
        config, board_profile=BoardProfile.static(*alpha0), settle_time=0.0, contact="point"
    )
    builder = DiagramBuilder()
    h = build_robot_on_board(builder, static)
    add_posture_hold(builder, h)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    pc = h.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    for name in m.SEA_JOINTS:
        if h.plant.HasJointNamed(name + m.MOTOR_SUFFIX, h.robot):
            h.plant.GetJointByName(name, h.robot).SetDamping(pc, SETTLE_SPRING_DAMPING)
    simulator.AdvanceTo(config.settle_time)
    return tuple(h.plant.GetPositions(pc, h.robot))


def settled_robot_positions(config: PlantConfig) -> np.ndarray:
    """Robot positions (instance ``q``) at rest under the posture hold on the initial board.

    Simulates ``config.settle_time`` seconds of the robot holding ``config.posture`` on the
    board held static at the profile's initial angles, with the spring damping raised to
    :data:`SETTLE_SPRING_DAMPING` so the sway dies out; cached per configuration.
    """
    # The rest pose depends on the board only through its initial angles: key the cache by
    # those, so runs that differ only in the later board motion share one settling run.
    alpha0 = evaluate_profile(config.board_profile, 0.0)[:2]
    key = dataclasses.replace(
        config, settle_time=float(config.settle_time), contact="point",
        board_profile=BoardProfile.static(float(alpha0[0]), float(alpha0[1])),
    )
    return np.array(_settled(key))


def set_default_stance(plant, robot, posture, board_angles=(0.0, 0.0)) -> None:
    """Default pose: ``posture`` with ``B`` on the board surface at the world origin.

    Args:
        plant: finalized plant.
        robot: robot model instance.
        posture: link-side posture (23,) [rad]; its feet must be flat and coplanar.
        board_angles: board ``[roll, pitch]`` [rad] (B is rotated with the board).
    """
    m.set_default_joint_posture(plant, robot, posture)
    context = plant.CreateDefaultContext()
    X_WB = RigidTransform(RotationMatrix(board_rotation(*board_angles)), np.zeros(3))
    X_WP = m.pelvis_pose_for_stance(plant, context, robot, X_WB)
    plant.SetDefaultFloatingBaseBodyPose(plant.GetBodyByName(m.PELVIS_BODY, robot), X_WP)


class PostureSource(LeafSystem):
    """Desired state of the robot's joint PDs: a fixed posture, optionally following the board.

    .. pydrake_system::

        name: PostureSource
        input_ports:
        - board_desired_state (optional)
        output_ports:
        - desired_state

    Input ``board_desired_state`` (4, optional): ``[roll, pitch, roll_dot, pitch_dot]``
    [rad, rad/s]. When connected, the ankle-pitch targets add the commanded board pitch so the
    legs stay upright while the board pitches (exact for pitch; roll is not compensated).

    Output ``desired_state`` (2n): ``[qd; vd]`` [rad, rad/s] in the robot's JointActuatorIndex
    order (the plant's desired-state port layout), n = 23.

    Args:
        plant: finalized plant.
        robot: robot model instance.
        posture: link-side posture (23, JOINT_NAMES order) [rad].
    """

    def __init__(self, plant, robot, posture):
        super().__init__()
        self._perm = m.actuator_permutation(plant, robot)
        self._q = np.asarray(posture, dtype=float)
        self._ankles = np.array([m.JOINT_NAMES.index(f"{s}_ankle_pitch") for s in "lr"], dtype=int)
        self._board = self.DeclareVectorInputPort("board_desired_state", 4)
        n = m.NUM_JOINTS
        self.DeclareVectorOutputPort("desired_state", BasicVector(2 * n), self._calc)

    def get_board_desired_state_input_port(self):
        """The optional board desired-state input port."""
        return self._board

    def _calc(self, context, output):
        q = self._q.copy()
        v = np.zeros_like(q)
        if self._board.HasValue(context):
            b = self._board.Eval(context)
            q[self._ankles] += b[1]
            v[self._ankles] += b[3]
        output.SetFromVector(np.concatenate([q[self._perm], v[self._perm]]))


def add_posture_hold(builder, handles: RobotOnBoard, posture=None, *, follow_board_pitch=False):
    """Connect a :class:`PostureSource` to the robot's desired-state port.

    Args:
        builder: the DiagramBuilder holding ``handles.plant``.
        handles: from :func:`build_robot_on_board`.
        posture: link-side posture (23,) [rad]; default ``handles.posture``.
        follow_board_pitch: add the commanded board pitch to the ankle-pitch targets.

    Returns:
        The PostureSource system.
    """
    posture = handles.posture if posture is None else posture
    source = builder.AddNamedSystem("posture", PostureSource(handles.plant, handles.robot, posture))
    builder.Connect(
        source.get_output_port(), handles.plant.get_desired_state_input_port(handles.robot)
    )
    if follow_board_pitch:
        builder.Connect(
            handles.board_source.get_output_port(), source.get_board_desired_state_input_port()
        )
    return source

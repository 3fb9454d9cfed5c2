"""Logic-based terrain inclination estimation, eqs. (17) to (21), as a Drake system.

The feet probe the terrain: their orientation in the world, from the IMU and the joint angles
(17), gives the base normal ``k_b`` (18) and the inclination ``alpha^foot`` (19); the estimate
``alpha^est`` follows it only while the COP is inside the firm-contact region (20), (21).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pydrake.math as dmath
from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.eigen_geometry import Quaternion_
from pydrake.math import RotationMatrix_
from pydrake.systems.framework import BasicVector_, LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from ._faults import all_finite, constants, floats_finite, scalar_value
from ._params import as_finite, as_pair, check_positive, set_frozen

_OWNER = "EstimatorParams"

#: Update modes: ``logic`` is eq. (20); ``always_update`` the paper's "without logic" comparison
#: (alpha^est = alpha^foot always); ``none`` never updates (alpha^est stays at its initial
#: value: the flat-ground assumption of a controller without estimation).
ESTIMATOR_MODES = ("logic", "always_update", "none")


@dataclass(frozen=True)
class EstimatorParams:
    """Parameters of :class:`LogicTerrainEstimator` (paper Sec. II-B, eq. 21); lengths in B [m].

    The firm-contact region ``[x_cop_minus, x_cop_plus] x [y_cop_minus, y_cop_plus]`` (bounds
    inclusive) must lie strictly inside the support polygon
    ``(x_cop_min, x_cop_max) x (y_cop_min, y_cop_max)``, as eq. (21) states:
    ``x_cop_min < x_cop_minus <= x_cop_plus < x_cop_max`` (same for y); else ``ValueError``
    naming the field.  The region and polygon defaults are the paper's values (Sec. II-B, after
    eq. 21); ``T``, ``alpha_est_init`` and ``fault_monitor`` are this project's choices.
    """

    mode: str = "logic"  # "logic" (eq. 20, the paper) | "always_update" | "none"; ESTIMATOR_MODES
    x_cop_minus: float = -0.03  # firm region, rear bound [m], Sec. II-B
    x_cop_plus: float = 0.10  # firm region, front bound [m], Sec. II-B
    y_cop_minus: float = -0.095  # firm region, right bound [m], Sec. II-B
    y_cop_plus: float = 0.095  # firm region, left bound [m], Sec. II-B
    x_cop_min: float = -0.06  # support polygon, heel edge [m], Sec. II-B
    x_cop_max: float = 0.13  # support polygon, toe edge [m], Sec. II-B
    y_cop_min: float = -0.123  # support polygon, right edge [m], Sec. II-B
    y_cop_max: float = 0.123  # support polygon, left edge [m], Sec. II-B
    T: float = 1e-3  # update period [s]; COMAN's 1 kHz loop (not in the paper, paper_notes.md)
    # initial alpha^est [x, y] [rad]; flat ground (project choice)
    alpha_est_init: tuple[float, float] = (0.0, 0.0)
    # Add the fault monitor (a second discrete state group and the ports fault, fault_count);
    # off by default (one state group, for Linearize); the closed loop turns it on.
    fault_monitor: bool = False

    def __post_init__(self):
        if not isinstance(self.fault_monitor, bool):
            raise ValueError(
                f"{_OWNER}.fault_monitor must be true or false (got {self.fault_monitor!r})"
            )
        if self.mode not in ESTIMATOR_MODES:
            raise ValueError(
                f"{_OWNER}.mode must be one of {', '.join(ESTIMATOR_MODES)} (got {self.mode!r})"
            )
        names = ("x_cop_minus", "x_cop_plus", "y_cop_minus", "y_cop_plus",
                 "x_cop_min", "x_cop_max", "y_cop_min", "y_cop_max")
        for name in names:
            set_frozen(self, name, as_finite(_OWNER, name, getattr(self, name)))
        for a in ("x", "y"):
            lo, hi = getattr(self, f"{a}_cop_min"), getattr(self, f"{a}_cop_max")
            minus, plus = getattr(self, f"{a}_cop_minus"), getattr(self, f"{a}_cop_plus")
            if not lo < hi:
                raise ValueError(
                    f"{_OWNER}.{a}_cop_min = {lo:g} must be < {a}_cop_max = {hi:g} m"
                )
            rule = f"(allowed: {a}_cop_min < {a}_cop_minus <= {a}_cop_plus < {a}_cop_max, eq. 21)"
            if not lo < minus:
                raise ValueError(
                    f"{_OWNER}.{a}_cop_minus = {minus:g} m must be > {a}_cop_min = {lo:g} m, "
                    f"inside the support polygon {rule}"
                )
            if not plus < hi:
                raise ValueError(
                    f"{_OWNER}.{a}_cop_plus = {plus:g} m must be < {a}_cop_max = {hi:g} m, "
                    f"inside the support polygon {rule}"
                )
            if not minus <= plus:
                raise ValueError(
                    f"{_OWNER}.{a}_cop_minus = {minus:g} m must be <= {a}_cop_plus = "
                    f"{plus:g} m {rule}"
                )
        set_frozen(self, "T", check_positive(_OWNER, "T", self.T))
        set_frozen(self, "alpha_est_init", as_pair(_OWNER, "alpha_est_init", self.alpha_est_init))

    def in_region(self, x_cop: float, y_cop: float) -> bool:
        """The firm-contact condition X and Y of eq. (21), bounds inclusive."""
        return bool(
            self.x_cop_minus <= x_cop <= self.x_cop_plus
            and self.y_cop_minus <= y_cop <= self.y_cop_plus
        )


@TemplateSystem.define("LogicTerrainEstimator_", T_list=(float, AutoDiffXd))
def LogicTerrainEstimator_(T):
    """Scalar-type template of :class:`LogicTerrainEstimator` (float and AutoDiffXd)."""

    class Impl(LeafSystem_[T]):
        r"""Terrain inclination from the feet, gated by the COP, eqs. (17) to (21).

        .. pydrake_system::

            name: LogicTerrainEstimator
            input_ports:
            - imu_orientation
            - q
            - p_cop
            output_ports:
            - alpha_est
            - alpha_foot
            - gate
            - fault (with params.fault_monitor)
            - fault_count (with params.fault_monitor)

        Input ports:

        - ``imu_orientation`` (4): quaternion ``[w, x, y, z]`` of the IMU frame (fixed on the
          pelvis) in the world W (normalised here; need not be unit).
        - ``q`` (23): link-side joint angles [rad], in ``joint_names`` order (default
          ``slopebal_drake.robot.model.JOINT_NAMES``).
        - ``p_cop`` (2): ``[x_cop, y_cop]`` in B [m] (from :class:`FootForceTorqueResultant`).

        Output ports (the discrete state: no direct feedthrough, one period of delay):

        - ``alpha_est`` (2): estimated terrain inclination ``[alpha_x, alpha_y]`` [rad], the
          rotation of B relative to W in eq. (19)'s convention (a board pitched front-down by
          ``beta`` gives ``alpha_y = +beta``; lowered on the right, ``alpha_x > 0``).
        - ``alpha_foot`` (2): inclination of the feet, eq. (19), same convention [rad].
        - ``gate`` (1): 1 if ``alpha_est`` was updated to ``alpha_foot`` at the last step
          (in mode ``logic``: the COP was inside the firm region; always 1 in
          ``always_update`` and 0 in ``none``, except on a faulty step), else 0 [-].
        - ``fault`` (1), only with ``params.fault_monitor``: 1 if the last step's inputs were
          invalid (see Faults), else 0.
        - ``fault_count`` (1), only with ``params.fault_monitor``: number of steps so far with
          invalid inputs [-].

        Equations, at step ``i``::

            R_W,Fs = R_W,IMU R_IMU,Fs(q)           s = l, r           (17), R_IMU,Fs by kinematics
            k_b = (R_W,Fl k + R_W,Fr k) / ||R_W,Fl k + R_W,Fr k||,  k = [0, 0, 1]          (18)
            alpha_x^foot = atan2(-k_b(y), k_b(z)),  alpha_y^foot = atan2(k_b(x), k_b(z))  (19)
            alpha^est(i) = alpha^foot(i)  if X and Y  else  alpha^est(i-1)         (20), errata
            X: x_cop^- <= x_cop <= x_cop^+,   Y: y_cop^- <= y_cop <= y_cop^+                (21)

        (errata of paper eq. 19: the second line is ``alpha_y``; eq. 20: the estimate holds its
        own previous value ``alpha^est(i-1)``, as the text says.)  ``R_IMU,Fs`` comes from the
        forward kinematics of ``plant`` (the rigid controller model) at the measured ``q``; the
        floating base of that plant is irrelevant (only relative poses are used).

        Decisions the paper leaves open:

        - State (one discrete group of 5): ``[alpha_est (2), alpha_foot (2), gate (1)]``,
          updated every ``params.T`` from t = 0; initially ``alpha_est = alpha_foot =
          params.alpha_est_init`` and ``gate = 0``.  :meth:`set_initial_state` sets it per
          context.
        - The gate uses the COP and ``alpha_foot`` of the same step ``i``; bounds inclusive.
        - Faults (issue 8): a step whose inputs are invalid (any NaN or inf in
          ``imu_orientation``, ``q`` or ``p_cop``, or a zero-norm quaternion, e.g. before a
          sensor's first sample) leaves ``alpha_est`` and ``alpha_foot`` unchanged (the last
          valid outputs are held) and closes the gate.  With ``params.fault_monitor`` a second
          discrete state group ``[fault, fault_count]`` records it (off by default, so that
          the block alone keeps one state group).
        - The foot frames' z axes are taken as the sole normals (``l_foot`` / ``r_foot`` are
          parallel to the soles in the COMAN-like model).

        Args:
            plant: a finalized kinematic ``MultibodyPlant`` holding joints named
                ``joint_names`` and the frames below; default (None):
                ``slopebal_drake.robot.model.make_controller_plant()`` (the rigid URDF).
            params: :class:`EstimatorParams` (defaults: the paper's region, mode ``logic``).
            joint_names: the order of the ``q`` input (default ``JOINT_NAMES``).
            imu_frame, left_foot_frame, right_foot_frame: frame names in ``plant``.
        """

        def _construct(
            self,
            plant=None,
            params: EstimatorParams | None = None,
            *,
            joint_names=None,
            imu_frame: str = "imu",
            left_foot_frame: str = "l_foot",
            right_foot_frame: str = "r_foot",
            converter=None,
        ):
            LeafSystem_[T].__init__(self, converter=converter)
            if plant is None:
                from slopebal_drake.robot.model import make_controller_plant

                plant, _ = make_controller_plant()
            if joint_names is None:
                from slopebal_drake.robot.model import JOINT_NAMES

                joint_names = JOINT_NAMES
            self.params = EstimatorParams() if params is None else params
            if not isinstance(self.params, EstimatorParams):
                raise TypeError("params must be an EstimatorParams")
            self.plant = plant
            self.joint_names = tuple(joint_names)
            self.frame_names = (imu_frame, left_foot_frame, right_foot_frame)
            self._plant_context = plant.CreateDefaultContext()
            self._q_plant = plant.GetPositions(self._plant_context)
            index = []
            for name in self.joint_names:
                if not plant.HasJointNamed(name):
                    raise ValueError(f"LogicTerrainEstimator: plant has no joint {name!r}")
                joint = plant.GetJointByName(name)
                if joint.num_positions() != 1:
                    raise ValueError(f"LogicTerrainEstimator: joint {name!r} is not 1-DOF")
                index.append(joint.position_start())
            self._q_index = np.array(index, dtype=int)
            # The joints are the plant's last positions in order (true of the controller plant:
            # the free pelvis first): the float path then builds q_plant as a list.
            n_q = plant.num_positions()
            self._q_prefix = (self._q_plant[: n_q - len(index)].tolist()
                              if index == list(range(n_q - len(index), n_q)) else None)
            self._frame_imu, self._frame_l, self._frame_r = (
                plant.GetFrameByName(n) for n in self.frame_names
            )
            p = self.params
            self._imu = self.DeclareVectorInputPort("imu_orientation", 4)
            self._q = self.DeclareVectorInputPort("q", len(self.joint_names))
            self._p_cop = self.DeclareVectorInputPort("p_cop", 2)
            x0 = np.array([*p.alpha_est_init, *p.alpha_est_init, 0.0])
            self._state_index = self.DeclareDiscreteState(BasicVector_[T](x0))
            if p.fault_monitor:
                self._fault_index = self.DeclareDiscreteState(BasicVector_[T](np.zeros(2)))
            self.DeclarePeriodicDiscreteUpdateEvent(p.T, 0.0, self._update)
            state = {self.xd_ticket()}
            self._alpha_est = self.DeclareVectorOutputPort(
                "alpha_est", 2, self._calc_alpha_est, prerequisites_of_calc=state
            )
            self._alpha_foot = self.DeclareVectorOutputPort(
                "alpha_foot", 2, self._calc_alpha_foot, prerequisites_of_calc=state
            )
            self._gate = self.DeclareVectorOutputPort(
                "gate", 1, self._calc_gate, prerequisites_of_calc=state
            )
            if p.fault_monitor:
                self._fault = self.DeclareVectorOutputPort(
                    "fault", 1, self._calc_fault, prerequisites_of_calc=state
                )
                self._fault_count = self.DeclareVectorOutputPort(
                    "fault_count", 1, self._calc_fault_count, prerequisites_of_calc=state
                )

        def _construct_copy(self, other, converter=None):
            plant = other.plant if T is float else other.plant.ToScalarType[T]()
            imu, left, right = other.frame_names
            Impl._construct(
                self,
                plant,
                other.params,
                joint_names=other.joint_names,
                imu_frame=imu,
                left_foot_frame=left,
                right_foot_frame=right,
                converter=converter,
            )

        # ---- ports --------------------------------------------------------------------------
        def get_imu_orientation_input_port(self):
            return self._imu

        def get_q_input_port(self):
            return self._q

        def get_p_cop_input_port(self):
            return self._p_cop

        def get_alpha_est_output_port(self):
            return self._alpha_est

        def get_alpha_foot_output_port(self):
            return self._alpha_foot

        def get_gate_output_port(self):
            return self._gate

        def get_fault_output_port(self):
            """The fault flag (only with ``params.fault_monitor``)."""
            return self._fault

        def get_fault_count_output_port(self):
            """The fault count (only with ``params.fault_monitor``)."""
            return self._fault_count

        # ---- computations -------------------------------------------------------------------
        def set_initial_state(self, context, alpha_est=None, alpha_foot=None, gate=None):
            """Set the state ``alpha_est`` (2), ``alpha_foot`` (2) [rad], ``gate`` (0 or 1)."""
            x = context.get_discrete_state(self._state_index).CopyToVector()
            if alpha_est is not None:
                x[0:2] = np.asarray(alpha_est).reshape(2)
            if alpha_foot is not None:
                x[2:4] = np.asarray(alpha_foot).reshape(2)
            if gate is not None:
                x[4] = 1.0 if gate else 0.0
            context.SetDiscreteState(self._state_index, x)

        def calc_alpha_foot(self, imu_wxyz, q):
            """``alpha^foot`` (2) from an IMU quaternion and joint angles, eqs. (17)-(19).

            Returns None if the quaternion is invalid (zero norm or not finite).
            """
            if T is float:
                alpha_foot = self._calc_alpha_foot_float(imu_wxyz, q)
                return None if alpha_foot is None else np.array(alpha_foot)
            imu_wxyz = np.asarray(imu_wxyz)
            norm2 = sum(v * v for v in imu_wxyz)
            norm2_value = norm2.value() if T is not float else norm2
            if not (np.isfinite(norm2_value) and norm2_value > 1e-12):
                return None
            R_WI = RotationMatrix_[T](Quaternion_[T](imu_wxyz / np.sqrt(norm2)))
            q_plant = np.array(self._q_plant, dtype=object if T is not float else float)
            q_plant[self._q_index] = q
            self.plant.SetPositions(self._plant_context, q_plant)
            k_sum = 0
            for frame in (self._frame_l, self._frame_r):
                R_IF = self.plant.CalcRelativeRotationMatrix(
                    self._plant_context, self._frame_imu, frame
                )
                k_sum = k_sum + (R_WI @ R_IF).matrix()[:, 2]  # (17), R_Wf k
            k_b = k_sum / np.sqrt(sum(v * v for v in k_sum))  # (18)
            return np.array([dmath.atan2(-k_b[1], k_b[2]), dmath.atan2(k_b[0], k_b[2])])  # (19)

        def _calc_alpha_foot_float(self, imu_wxyz, q):
            """:meth:`calc_alpha_foot` for floats: the same equations, fewer temporaries.

            ``R_W,Fl k + R_W,Fr k = R_W,IMU (R_IMU,Fl k + R_IMU,Fr k)`` and a rotation keeps
            the norm, so (18) normalises the sum of the two z axes in the IMU frame, rotated.
            """
            w, x, y, z = (imu_wxyz.tolist() if isinstance(imu_wxyz, np.ndarray)
                          else [float(v) for v in imu_wxyz])
            norm2 = w * w + x * x + y * y + z * z
            if not (math.isfinite(norm2) and norm2 > 1e-12):
                return None
            if self._q_prefix is not None:  # lists: no numpy call (see _faults.frozen_tuple)
                q_plant = self._q_prefix + (q.tolist() if isinstance(q, np.ndarray)
                                            else [float(v) for v in q])
            else:
                q_plant = self._q_plant.copy()
                q_plant[self._q_index] = q
            plant, ctx, frame_imu = self.plant, self._plant_context, self._frame_imu
            plant.SetPositions(ctx, q_plant)
            # (``RotationMatrix.col`` would return a view of a temporary: use ``matrix()``.)
            z_l = plant.CalcRelativeRotationMatrix(ctx, frame_imu, self._frame_l).matrix()
            z_r = plant.CalcRelativeRotationMatrix(ctx, frame_imu, self._frame_r).matrix()
            (_, _, a_l), (_, _, b_l), (_, _, c_l) = z_l.tolist()
            (_, _, a_r), (_, _, b_r), (_, _, c_r) = z_r.tolist()
            a, b, c = a_l + a_r, b_l + b_r, c_l + c_r  # (17), summed, in the IMU frame
            s = 2.0 / norm2  # R_WI of the (unnormalised) quaternion, applied to z_I
            k = (
                a * (1.0 - s * (y * y + z * z)) + b * s * (x * y - w * z) + c * s * (x * z + w * y),
                a * s * (x * y + w * z) + b * (1.0 - s * (x * x + z * z)) + c * s * (y * z - w * x),
                a * s * (x * z - w * y) + b * s * (y * z + w * x) + c * (1.0 - s * (x * x + y * y)),
            )
            n = math.sqrt(k[0] * k[0] + k[1] * k[1] + k[2] * k[2])  # (18)
            return (math.atan2(-k[1] / n, k[2] / n), math.atan2(k[0] / n, k[2] / n))

        def _inputs_finite(self, imu, q, cop) -> bool:
            return floats_finite(imu, q, cop) if T is float else all_finite(imu, q, cop)

        def _update_float(self, context, discrete_state):
            """:meth:`_update` for floats, with Python floats and lists (same decisions)."""
            p = self.params
            # x = [alpha_est (2), alpha_foot (2)], then the gate appended
            x = context.get_discrete_state(self._state_index).get_value().tolist()[0:4]
            imu, q, cop = self._imu.Eval(context), self._q.Eval(context), self._p_cop.Eval(context)
            imu, q, cop = imu.tolist(), q.tolist(), cop.tolist()
            new_foot = (self._calc_alpha_foot_float(imu, q) if floats_finite(imu, q, cop)
                        else None)
            faulty = new_foot is None
            if faulty:
                update = False  # hold alpha_est and alpha_foot
            else:
                x[2:4] = new_foot
                if p.mode == "logic":
                    update = p.in_region(cop[0], cop[1])  # (21)
                else:
                    update = p.mode == "always_update"
            if update:
                x[0:2] = new_foot  # (20)
            x.append(1.0 if update else 0.0)
            discrete_state.get_mutable_vector(self._state_index).set_value(x)
            if p.fault_monitor:
                count = context.get_discrete_state(self._fault_index).get_value().tolist()[1]
                discrete_state.get_mutable_vector(self._fault_index).set_value(
                    [float(faulty), count + float(faulty)])

        def _update(self, context, discrete_state):
            if T is float:
                self._update_float(context, discrete_state)
                return
            p = self.params
            x = context.get_discrete_state(self._state_index).CopyToVector()
            alpha_est, alpha_foot = x[0:2], x[2:4]
            imu, q, cop = self._imu.Eval(context), self._q.Eval(context), self._p_cop.Eval(context)
            new_foot = self.calc_alpha_foot(imu, q) if self._inputs_finite(imu, q, cop) else None
            faulty = new_foot is None
            if faulty:
                update = False  # hold alpha_est and alpha_foot
            else:
                alpha_foot = new_foot
                if p.mode == "logic":
                    cop = [c.value() for c in cop]  # AutoDiffXd: the gate reads values
                    update = p.in_region(cop[0], cop[1])  # (21)
                else:
                    update = p.mode == "always_update"
            if update:
                alpha_est = alpha_foot  # (20)
            discrete_state.get_mutable_vector(self._state_index).set_value(
                np.array([*alpha_est, *alpha_foot, 1.0 if update else 0.0])
            )
            if p.fault_monitor:  # floats returned above, by _update_float
                count = scalar_value(context.get_discrete_state(self._fault_index)[1])
                values = constants(T, [float(faulty), count + float(faulty)])
                discrete_state.get_mutable_vector(self._fault_index).set_value(values)

        def _calc_alpha_est(self, context, output):
            output.SetFromVector(context.get_discrete_state(self._state_index).CopyToVector()[0:2])

        def _calc_alpha_foot(self, context, output):
            output.SetFromVector(context.get_discrete_state(self._state_index).CopyToVector()[2:4])

        def _calc_gate(self, context, output):
            output.SetFromVector(context.get_discrete_state(self._state_index).CopyToVector()[4:5])

        def _calc_fault(self, context, output):
            output.SetFromVector(context.get_discrete_state(self._fault_index).CopyToVector()[0:1])

        def _calc_fault_count(self, context, output):
            output.SetFromVector(context.get_discrete_state(self._fault_index).CopyToVector()[1:2])

    return Impl


#: The float instantiation; ``LogicTerrainEstimator(plant, params)``.
LogicTerrainEstimator = LogicTerrainEstimator_[None]

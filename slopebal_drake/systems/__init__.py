"""The paper's blocks (Fig. 2) as Drake systems, one module per block.

Two-axis vectors are ordered ``[x, y]`` = ``[lateral (about x), sagittal (about y)]``; frames and
signs are those of ``docs/design.md``.  Parameters live in frozen dataclasses whose defaults are
the paper's values; :func:`load_params` reads any of them from YAML.

``Foo_`` is the scalar-type template of block ``Foo`` (``Foo = Foo_[None]``, the float system);
the five blocks exported here support ``ToAutoDiffXd()`` (``DiscreteAdmittance``,
``InclinationFilter`` and ``FootForceTorqueResultant`` also ``ToSymbolic()``).  The other
modules' systems (``ComInverseKinematics``, the baselines ``ImuPiEstimator`` and
``CopIntegralEstimator``, ``SensorDelay``) are float-only (plain ``LeafSystem``).
"""

from ._params import load_params
from .attitude_compensator import (
    TILT_MODELS,
    AttitudeCompensator,
    AttitudeCompensator_,
    CompensatorParams,
)
from .discrete_admittance import (
    K_S_IDENTIFIED,
    AdmittanceParams,
    DiscreteAdmittance,
    DiscreteAdmittance_,
)
from .foot_force_torque_resultant import (
    FootForceTorqueParams,
    FootForceTorqueResultant,
    FootForceTorqueResultant_,
)
from .inclination_filter import FilterParams, InclinationFilter, InclinationFilter_
from .logic_terrain_estimator import (
    ESTIMATOR_MODES,
    EstimatorParams,
    LogicTerrainEstimator,
    LogicTerrainEstimator_,
)

__all__ = [
    "ESTIMATOR_MODES",
    "K_S_IDENTIFIED",
    "TILT_MODELS",
    "AdmittanceParams",
    "AttitudeCompensator",
    "AttitudeCompensator_",
    "CompensatorParams",
    "DiscreteAdmittance",
    "DiscreteAdmittance_",
    "EstimatorParams",
    "FilterParams",
    "FootForceTorqueParams",
    "FootForceTorqueResultant",
    "FootForceTorqueResultant_",
    "InclinationFilter",
    "InclinationFilter_",
    "LogicTerrainEstimator",
    "LogicTerrainEstimator_",
    "load_params",
]

"""Simulate a built :class:`~slopebal_drake.diagram.ClosedLoop` and collect what it recorded.

The whole diagram is advanced by one ``Simulator`` in chunks (for the progress bar and the fall
check).  A fall (pelvis lower than ``FALL_DROP_M`` below its start, or tilted more than
``FALL_TILT_RAD``) stops the run early; a solver error (for example SAP reporting NaN) is caught
and recorded.  Either way the logs recorded until then are returned.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from tqdm.auto import tqdm

from slopebal_drake.diagram import ClosedLoop, collect_logs

FALL_DROP_M = 0.12  # [m], pelvis drop that counts as a fall
FALL_TILT_RAD = math.radians(35.0)  # [rad], pelvis tilt from the vertical that counts as a fall
CHUNK_S = 0.05  # [s], simulated time between progress updates and fall checks


@dataclass
class RunResult:
    """What one simulation produced.

    Attributes:
        logs: channel mapping (see :mod:`slopebal_drake.metrics`).
        fell: True if the fall criterion was met.
        fall_time_s: first logged time the criterion held [s], or None.
        sim_time_s: simulated time reached [s].
        wall_time_s: wall-clock time of the simulation [s].
        error: the solver's error message, or None.
    """

    logs: dict
    fell: bool
    fall_time_s: float | None
    sim_time_s: float
    wall_time_s: float
    error: str | None = None

    @property
    def realtime_factor(self) -> float:
        """Simulated time over wall time."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("nan")


def fall_mask(logs: dict) -> np.ndarray:
    """Boolean per log sample: pelvis dropped or tilted past the fall thresholds."""
    height = logs["pelvis_height"][0]
    rpy = logs["pelvis_rpy"]
    tilt = np.arccos(np.clip(np.cos(rpy[0]) * np.cos(rpy[1]), -1.0, 1.0))
    return (height < height[0] - FALL_DROP_M) | (tilt > FALL_TILT_RAD)


def pelvis_fallen(X_WPelvis, z0: float) -> bool:
    """The fall rule of :func:`fall_mask` on one pelvis pose: dropped by ``FALL_DROP_M`` below
    ``z0`` [m] or tilted more than ``FALL_TILT_RAD`` from the vertical."""
    tilt = math.acos(float(np.clip(X_WPelvis.rotation().matrix()[2, 2], -1.0, 1.0)))
    return X_WPelvis.translation()[2] < z0 - FALL_DROP_M or tilt > FALL_TILT_RAD


def simulate(loop: ClosedLoop, duration: float, *, progress: bool = True,
             label: str | None = None) -> RunResult:
    """Run ``loop`` for ``duration`` seconds (or until a fall or a solver error)."""
    simulator = Simulator(loop.diagram)
    if loop.replay is not None:
        loop.replay.start(simulator)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    plant = loop.plant
    plant_context = plant.GetMyContextFromRoot(context)
    pelvis = plant.GetBodyByName("pelvis", loop.robot_on_board.robot)
    z0 = plant.EvalBodyPoseInWorld(plant_context, pelvis).translation()[2]
    error = None
    fell_early = False
    bar = tqdm(total=round(duration, 6), unit="sim s", disable=not progress,
               desc=label or loop.diagram.get_name(), leave=False,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} sim s "
                          "[{elapsed}<{remaining}]")
    start = time.perf_counter()
    t = 0.0
    try:
        while t < duration - 1e-9:
            t_next = min(duration, t + CHUNK_S)
            simulator.AdvanceTo(t_next)
            bar.update(t_next - t)
            t = t_next
            if pelvis_fallen(plant.EvalBodyPoseInWorld(plant_context, pelvis), z0):
                fell_early = True
                break
    except RuntimeError as e:  # e.g. SAP: "The Hessian of the momentum cost ... is NaN"
        error = " ".join(str(e).split())[:500]
    wall = time.perf_counter() - start
    bar.close()
    logs = collect_logs(loop, context)
    mask = fall_mask(logs) if logs["t"].size else np.zeros(0, bool)
    fell = bool(fell_early or mask.any())
    fall_time = float(logs["t"][np.argmax(mask)]) if mask.any() else (
        float(context.get_time()) if fell_early else None)
    return RunResult(logs=logs, fell=fell, fall_time_s=fall_time,
                     sim_time_s=float(context.get_time()), wall_time_s=wall, error=error)

"""Standing demo: the robot holds its nominal posture with the joint controllers alone.

:func:`simulate_stand` runs the robot on the level board for a few seconds and returns the
recorded signals and the metrics; :func:`run_stand` also writes ``metrics.json`` and
``stand.png`` into a folder (``slopebal run stand --out DIR``).

Metrics:
    ``fell``: the pelvis dropped more than :data:`FALL_HEIGHT_DROP` below its start height or
        tilted more than :data:`FALL_TILT` from vertical at any logged time (or the simulation
        failed).
    ``pelvis_height_drift_m``: max |z_pelvis(t) - z_pelvis(0)| [m].
    ``max_foot_slip_m``: max horizontal (board-plane) displacement of either foot relative to
        the board since t = 0 [m].
    ``ft_weight_error_rel``: max over t >= :data:`FT_CHECK_START` of
        |sum of the two sensors' f_z - m_above g| / (m_above g) [-], m_above the robot mass
        above the F/T sensors.
    ``realtime_factor``: simulated time / wall time of the simulation [-].
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from slopebal_drake.robot.board import BoardProfile
from slopebal_drake.robot.plant import PlantConfig, add_posture_hold, build_robot_on_board
from slopebal_drake.sensors import SUMMARY_INDEX, add_sensors

GRAVITY = 9.81  # [m/s^2], Drake's default gravity magnitude
FALL_HEIGHT_DROP = 0.10  # [m]
FALL_TILT = math.radians(30.0)  # [rad]
FT_CHECK_START = 0.5  # [s]
LOG_PERIOD = 0.01  # [s]


@dataclass(frozen=True)
class StandConfig:
    """Options of the standing demo.

    Attributes:
        duration: simulated time [s].
        contact: "point" or "hydroelastic".
        variant: "series_elastic" or "rigid".
        board_profile: board motion (level by default).
        follow_board_pitch: ankle-pitch targets follow the commanded board pitch.
        log_period: sample period of the recorded signals [s].
    """

    duration: float = 5.0
    contact: str = "point"
    variant: str = "series_elastic"
    board_profile: BoardProfile = field(default_factory=BoardProfile.flat)
    follow_board_pitch: bool = False
    log_period: float = LOG_PERIOD

    def __post_init__(self):
        if not (self.duration > 0.0 and math.isfinite(self.duration)):
            raise ValueError(f"duration must be a positive number of seconds, got {self.duration}")


@dataclass
class StandResult:
    """Recorded signals and metrics of a standing run.

    Attributes:
        t: sample times (N,) [s].
        summary: ground-truth summary (23, N), rows as ``sensors.SUMMARY_FIELDS``.
        wrench_left, wrench_right: F/T readings (6, N), ``[torque; force]`` in the sensor frames.
        board_desired: commanded board state (4, N).
        weight_above_sensors: m_above g [N].
        metrics: the metrics dictionary (see the module docstring).
        config: the StandConfig.
    """

    t: np.ndarray
    summary: np.ndarray
    wrench_left: np.ndarray
    wrench_right: np.ndarray
    board_desired: np.ndarray
    weight_above_sensors: float
    metrics: dict
    config: StandConfig

    def signal(self, name: str) -> np.ndarray:
        """One ground-truth summary row by name (e.g. "pelvis_z")."""
        return self.summary[SUMMARY_INDEX[name]]


def compute_metrics(t, summary, wrench_left, wrench_right, weight, sim_time, wall_time, error=""):
    """Metrics of a standing run from its recorded signals (see the module docstring)."""
    z = summary[SUMMARY_INDEX["pelvis_z"]]
    tilt = summary[SUMMARY_INDEX["pelvis_tilt"]]
    feet = summary[SUMMARY_INDEX["l_foot_board_x"] : SUMMARY_INDEX["r_foot_board_z"] + 1]
    slip = 0.0
    for k in (0, 3):
        d = feet[k : k + 2] - feet[k : k + 2, :1]
        slip = max(slip, float(np.max(np.linalg.norm(d, axis=0))))
    finite = np.all(np.isfinite(z)) and np.all(np.isfinite(tilt))
    fell = bool(
        error or not finite or np.any(z < z[0] - FALL_HEIGHT_DROP) or np.any(tilt > FALL_TILT)
    )
    window = t >= min(FT_CHECK_START, t[-1])
    fz = wrench_left[5, window] + wrench_right[5, window]
    metrics = {
        "fell": fell,
        "pelvis_height_drift_m": float(np.max(np.abs(z - z[0]))) if finite else float("nan"),
        "max_foot_slip_m": slip,
        "ft_weight_error_rel": float(np.max(np.abs(fz - weight)) / weight),
        "realtime_factor": float(sim_time / wall_time) if wall_time > 0 else float("inf"),
        "simulated_time_s": float(sim_time),
        "wall_time_s": float(wall_time),
        "pelvis_height_start_m": float(z[0]),
        "max_pelvis_tilt_rad": float(np.max(tilt)),
        "weight_above_sensors_N": float(weight),
    }
    if error:
        metrics["error"] = error
    return metrics


def simulate_stand(config: StandConfig = StandConfig()) -> StandResult:
    """Simulate the robot holding the nominal posture; return the signals and metrics."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import LogVectorOutput

    builder = DiagramBuilder()
    handles = build_robot_on_board(
        builder,
        PlantConfig(
            variant=config.variant, contact=config.contact, board_profile=config.board_profile
        ),
    )
    add_posture_hold(builder, handles, follow_board_pitch=config.follow_board_pitch)
    sensors = add_sensors(builder, handles)
    period = config.log_period
    logs = {
        "summary": LogVectorOutput(
            sensors.ground_truth.GetOutputPort("summary"), builder, publish_period=period
        ),
        "wl": LogVectorOutput(sensors.ft.GetOutputPort("wrench_left"), builder, period),
        "wr": LogVectorOutput(sensors.ft.GetOutputPort("wrench_right"), builder, period),
        "board": LogVectorOutput(handles.board_source.get_output_port(), builder, period),
    }
    diagram = builder.Build()
    diagram.set_name("stand")
    simulator = Simulator(diagram)
    simulator.Initialize()
    error = ""
    start = time.perf_counter()
    try:
        simulator.AdvanceTo(config.duration)
    except RuntimeError as exc:  # SAP failure (NaN) counts as a fall
        error = str(exc).splitlines()[0]
    wall = time.perf_counter() - start
    context = simulator.get_context()
    data = {k: log.FindLog(context) for k, log in logs.items()}
    t = data["summary"].sample_times()
    weight = handles.mass_above_sensors() * GRAVITY
    summary = data["summary"].data()
    wl, wr = data["wl"].data(), data["wr"].data()
    metrics = compute_metrics(t, summary, wl, wr, weight, context.get_time(), wall, error)
    return StandResult(t, summary, wl, wr, data["board"].data(), weight, metrics, config)


def plot_stand(result: StandResult):
    """Figure of a standing run: pelvis height, foot slip, F/T force sum, COP and COM in B."""
    import matplotlib.pyplot as plt

    t = result.t
    fig, ax = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    z = result.signal("pelvis_z")
    ax[0, 0].plot(t, 1e3 * (z - z[0]))
    ax[0, 0].set_ylabel("pelvis height change [mm]")
    for s, c in (("l", "C0"), ("r", "C1")):
        xy = np.vstack([result.signal(f"{s}_foot_board_x"), result.signal(f"{s}_foot_board_y")])
        ax[0, 1].plot(t, 1e3 * np.linalg.norm(xy - xy[:, :1], axis=0), c, label=f"{s} foot")
    ax[0, 1].set_ylabel("foot slip on the board [mm]")
    ax[0, 1].legend()
    fz = result.wrench_left[5] + result.wrench_right[5]
    ax[1, 0].plot(t, result.wrench_left[5], label="left f_z")
    ax[1, 0].plot(t, result.wrench_right[5], label="right f_z")
    ax[1, 0].plot(t, fz, label="sum")
    ax[1, 0].axhline(result.weight_above_sensors, color="k", ls="--", label="weight above sensors")
    ax[1, 0].set_ylabel("F/T force [N]")
    ax[1, 0].set_ylim(0.0, 1.3 * result.weight_above_sensors)
    ax[1, 0].legend(fontsize=8)
    ax[1, 1].plot(t, 1e3 * result.signal("cop_B_x"), label="COP x (contact)")
    ax[1, 1].plot(t, 1e3 * result.signal("com_B_x"), label="COM x")
    ax[1, 1].plot(t, 1e3 * result.signal("cop_B_y"), label="COP y (contact)")
    ax[1, 1].set_ylabel("in B [mm]")
    ax[1, 1].legend(fontsize=8)
    for a in ax[1]:
        a.set_xlabel("t [s]")
    m = result.metrics
    fig.suptitle(
        f"stand ({result.config.variant}, {result.config.contact} contact): "
        f"fell={m['fell']}, drift {1e3 * m['pelvis_height_drift_m']:.2f} mm, "
        f"slip {1e3 * m['max_foot_slip_m']:.3f} mm, "
        f"F/T error {100 * m['ft_weight_error_rel']:.2f} %"
    )
    fig.tight_layout()
    return fig


def run_stand(out_dir, config: StandConfig = StandConfig()) -> dict:
    """Simulate, then write ``out_dir/metrics.json`` and ``out_dir/stand.png``; return metrics.
    An earlier run's outputs in ``out_dir`` are removed first
    (:func:`slopebal_drake.experiments.remove_previous_outputs`)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from slopebal_drake.experiments import remove_previous_outputs

    out = Path(out_dir)
    remove_previous_outputs(out)
    out.mkdir(parents=True, exist_ok=True)
    result = simulate_stand(config)
    cfg = asdict(config)
    cfg.pop("board_profile")
    payload = {**result.metrics, "config": cfg}
    (out / "metrics.json").write_text(json.dumps(payload, indent=2) + "\n")
    fig = plot_stand(result)
    fig.savefig(out / "stand.png", dpi=110)
    plt.close(fig)
    return result.metrics

"""Does the closed loop's start-up transient change Experiment I's recovery?

``python tools/impact_release_time.py [CONTACT] [SPEED] [RELEASE ...]`` (defaults: ``point``,
``0.64`` m/s, releases ``1.0 3.0`` s) runs ``experiment_I`` with the logic estimator at the given
impact speed and contact model, once per bob release time, each until 3.6 s after the strike,
and prints per run: the strike time, the waist pitch averaged over the 0.2 s before it (the
reference of ``recovery_time_s``) and its change over those 0.2 s, whether the robot fell,
``recovery_time_s`` and ``final_waist_pitch_offset_deg``.

The robot starts from its rest pose under the posture hold and takes about 2.5 s to settle into
the closed loop's (waist pitch -1.59 deg on point contact); ``experiment_I`` releases the bob at
1.0 s, inside that transient. ``docs/experiment_I.md`` quotes this tool's output for
``point 0.64`` and ``hydroelastic 0.49``. Ground truth (the pelvis attitude) is an evaluation,
never a controller input.
"""

import argparse
import sys

import numpy as np

from slopebal_drake import metrics as mt
from slopebal_drake.cli import positive_float
from slopebal_drake.diagram import build_diagram
from slopebal_drake.experiments import impact_time
from slopebal_drake.run import simulate
from slopebal_drake.scenario import load_scenario
from slopebal_drake.sweep import set_scenario_value

AFTER_STRIKE_S = 3.6  # [s] simulated after the strike


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("contact", nargs="?", default="point", choices=("point", "hydroelastic"),
                        help="contact model (point)")
    parser.add_argument("speed", nargs="?", type=positive_float, default=0.64,
                        help="impact speed [m/s] (0.64)")
    parser.add_argument("release", nargs="*", type=positive_float, default=[1.0, 3.0],
                        help="bob release times [s] (1.0 3.0)")
    args = parser.parse_args(argv)
    contact, speed = args.contact, args.speed
    for release in args.release:
        s = load_scenario("experiment_I")
        set_scenario_value(s, "contact", contact)
        set_scenario_value(s, "impact_speed_m_s", speed)
        s.impact.release_time_s = release
        t_imp = impact_time(s)
        s.duration_s = t_imp + AFTER_STRIKE_S
        r = simulate(build_diagram(s, estimator_mode="logic"), s.duration_s, progress=False)
        m = mt.impact_metrics(r.logs, t_imp, r.fell)
        t = r.logs["t"]
        pitch = np.degrees(r.logs["pelvis_rpy"][1])
        before = pitch[(t >= t_imp - 0.2) & (t <= t_imp)]
        rec, off = m["recovery_time_s"], m["final_waist_pitch_offset_deg"]
        print(f"{contact}, {speed} m/s, release {release:.2f} s: strike {t_imp:.3f} s, "
              f"waist pitch before {before.mean():.3f} deg (change {before[-1] - before[0]:+.3f} "
              f"over 0.2 s), fell {r.fell}, recovery "
              f"{'-' if rec is None else f'{rec:.3f} s'}, settled "
              f"{'-' if off is None else f'{off:+.3f} deg'} from the reference", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

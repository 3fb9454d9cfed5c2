"""Where the COP is when the soles start to roll onto their heels after Experiment I's strike.

``python tools/heel_roll.py [CONTACT SPEED ...]`` (default: ``point 0.70 hydroelastic 0.50``,
each just below the logic variant's limit on that contact model) runs ``experiment_I`` with the
logic estimator at the given impact speed [m/s] for 4 s and prints, for sole tilts of 0.1 to
2 deg, when after the strike the tilt first exceeds it and where the COP (simulator's contact
COP and the F/T one, x in B) was then, and the rearmost COP after the strike.  On point contact
the sole stays flat until the COP is at the heel edge (-6 cm); on the hydroelastic pads it rolls
progressively as the pad under the heel compresses.  Ground truth from the simulator: an
evaluation, never a controller input.
"""

import sys

import numpy as np

from slopebal_drake.diagram import build_diagram
from slopebal_drake.experiments import impact_time
from slopebal_drake.run import simulate
from slopebal_drake.scenario import load_scenario
from slopebal_drake.sweep import set_scenario_value

TILTS_DEG = (0.1, 0.25, 0.5, 1.0, 2.0)


def report(contact: str, speed: float) -> None:
    s = load_scenario("experiment_I")
    set_scenario_value(s, "contact", contact)
    set_scenario_value(s, "impact_speed_m_s", speed)
    s.duration_s = 4.0
    run = simulate(build_diagram(s, estimator_mode="logic"), s.duration_s, progress=False)
    logs, t_impact = run.logs, impact_time(s)
    t = logs["t"]
    tilt = np.degrees(logs["foot_tilt"].max(axis=0))
    cop_true, cop_ft = logs["p_cop_true"][0] * 100.0, logs["p_cop"][0] * 100.0
    after = t > t_impact
    print(f"{contact}, {speed:.3f} m/s: {'falls' if run.fell else 'stands'}")
    for threshold in TILTS_DEG:
        idx = np.flatnonzero(after & (tilt > threshold))
        if idx.size:
            k = idx[0]
            print(f"  sole tilt > {threshold:4.2f} deg from {t[k] - t_impact:.3f} s after the "
                  f"strike: COP {cop_true[k]:+.2f} cm (F/T {cop_ft[k]:+.2f} cm)")
        else:
            print(f"  sole tilt never > {threshold:4.2f} deg")
    print(f"  rearmost COP after the strike: {cop_true[after].min():+.2f} cm "
          f"(F/T {cop_ft[after].min():+.2f} cm)")


def main(argv: list[str]) -> int:
    args = argv or ["point", "0.70", "hydroelastic", "0.50"]
    if len(args) % 2:
        print("usage: python tools/heel_roll.py [CONTACT SPEED ...]", file=sys.stderr)
        return 2
    for contact, speed in zip(args[::2], args[1::2], strict=True):
        report(contact, float(speed))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

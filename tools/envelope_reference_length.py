"""Does an envelope run's outcome depend on the controller's COM reference? (docs/studies.md)

Runs one run of the ``envelope`` study with the controller's initial COM reference ``p_BCom``
(which also sets the pendulum length ``l = |p_BCom|`` of eq. 15 that the IK keeps) taken as:

- ``today``: the rigid model's COM of the commanded posture (what ``build_diagram`` uses);
- ``sagged``: the simulated robot's COM at its sagged rest pose (the reference before commit
  ``3b60770``: a 0.84 deg backward lean, so a jolt at the first tick, and a 0.9 mm shorter l);
- ``short_l``: today's direction with the sagged reference's length (no jolt, the old ``l``);
- ``sagged_lean``: the sagged reference's direction with today's length (the jolt, today's ``l``).

    python tools/envelope_reference_length.py roll_sine logic 8 1
    python tools/envelope_reference_length.py pitch_sine logic 24 4 --variants today short_l

Measured on 2026-12-21: roll 8 deg p-p at 1 s, logic: today falls at 3.645 s, sagged holds,
short_l holds, sagged_lean falls at 3.645 s.  This is an evaluation script: it replaces
``model.nominal_com_in_base`` for the run, which no controller code does.
"""

import argparse

import numpy as np

from slopebal_drake import diagram, sweep
from slopebal_drake.diagram import build_diagram
from slopebal_drake.run import simulate

VARIANTS = ("today", "sagged", "short_l", "sagged_lean")


def sagged_reference(scenario, mode) -> np.ndarray:
    """The simulated robot's COM in B at its rest pose (the pre-``3b60770`` reference) [m]."""
    handles = build_diagram(scenario, estimator_mode=mode)
    plant, robot = handles.plant, handles.robot_on_board.robot
    ctx = plant.CreateDefaultContext()
    com_W = plant.CalcCenterOfMassPositionInWorld(ctx, [robot])
    X_WB = diagram.m.base_frame_from_feet(
        *[plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName(n, robot))
          for n in diagram.m.FOOT_BODIES])
    return X_WB.inverse().multiply(com_W)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("family", choices=("pitch_sine", "roll_sine"))
    parser.add_argument("mode", choices=("logic", "always_update", "none", "imu_pi",
                                         "cop_integral"))
    parser.add_argument("p2p_deg", type=float)
    parser.add_argument("period_s", type=float)
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    args = parser.parse_args()
    runs = {(r.group, r.mode, dict(r.params).get("p2p_deg"), dict(r.params).get("period_s")): r
            for r in sweep.expand_study(sweep.load_study("envelope"))}
    key = (args.family, args.mode, args.p2p_deg, args.period_s)
    if key not in runs:
        parser.error(f"no envelope run {key}: p2p_deg in 4-24 (step 4), period_s in 1-6")
    run = runs[key]
    scenario = sweep.scenario_for_run(run)
    today = diagram.m.nominal_com_in_base
    old = sagged_reference(scenario, run.mode)
    try:
        for variant in args.variants:
            used = {}

            def reference(posture, variant=variant, used=used):
                new = today(posture)
                used["p"] = {"today": new, "sagged": old,
                             "short_l": new * np.linalg.norm(old) / np.linalg.norm(new),
                             "sagged_lean": old * np.linalg.norm(new) / np.linalg.norm(old),
                             }[variant]
                return used["p"]
            diagram.m.nominal_com_in_base = reference
            result = simulate(build_diagram(scenario, estimator_mode=run.mode),
                              scenario.duration_s, progress=False)
            diagram.m.nominal_com_in_base = today
            outcome = (f"falls at {result.fall_time_s:.3f} s" if result.fell
                       else f"holds {scenario.duration_s:g} s")
            print(f"{args.family} {args.mode} {args.p2p_deg:g} deg, {args.period_s:g} s, "
                  f"{variant:12s} p_BCom = {np.round(used['p'], 5)} m: {outcome}",
                  flush=True)
    finally:
        diagram.m.nominal_com_in_base = today


if __name__ == "__main__":
    main()

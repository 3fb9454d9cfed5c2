"""How Experiment I's bob pushes the robot: the strike, the follow-through, and the lean after.

``python tools/impact_momentum.py [SCENARIO]`` (default ``experiment_I``) simulates the
scenario's closed loop (logic estimator, its contact model) from 20 ms before the computed
impact time to the end of the scenario (or until the robot falls) and prints:

* the strike, every 6 ms for 80 ms: the bob's speed (pendulum rate times length) and the robot's
  COM velocity along x;
* the follow-through: the impulse the bob has delivered to the robot (the bob-torso contact
  force integrated at the plant step by the diagram's ``bob_push`` monitor), and whether the
  two still touch, at a few times after the impact;
* the lean: if the bob still rests against the torso at the end, the force it presses with,
  beside the static value ``m g sin(phi)``. The bob hangs 5 deg from the vertical when it
  touches the standing robot, so once it has stopped it leans on the torso until it is removed.

Ground truth from the simulator: an evaluation, never a controller input.
"""

import math
import sys

from pydrake.systems.analysis import Simulator

from slopebal_drake.diagram import build_diagram
from slopebal_drake.experiments import impact_time
from slopebal_drake.props import GRAVITY
from slopebal_drake.run import pelvis_fallen
from slopebal_drake.scenario import load_scenario

STRIKE_WINDOW_S = 0.08
REPORT_AFTER_S = (0.015, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 3.0, 4.0)


def main(name: str = "experiment_I") -> int:
    s = load_scenario(name)
    loop = build_diagram(s)
    plant, robot = loop.plant, loop.robot_on_board.robot
    simulator = Simulator(loop.diagram)
    simulator.Initialize()
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    joint = plant.GetJointByName("impact_pendulum_joint")
    monitor = loop.diagram.GetSubsystemByName("bob_push")  # props.BobPushMonitor
    monitor_context = monitor.GetMyContextFromRoot(simulator.get_context())

    def bob_push() -> tuple[float, float, bool]:
        """The bob's x force on the robot (W) [N], its impulse so far [N s], whether they touch."""
        fx, impulse = monitor.get_output_port().Eval(monitor_context)[:2]
        return fx, impulse, fx != 0.0

    t_impact = impact_time(s)
    dt = 0.001
    strike, marks = [], []
    t, first_touch = t_impact - 0.02, None
    simulator.AdvanceTo(t)
    pelvis = plant.GetBodyByName("pelvis", robot)
    z0 = plant.EvalBodyPoseInWorld(context, pelvis).translation()[2]
    pending = list(REPORT_AFTER_S)
    while t < s.duration_s - 1e-9:
        t += dt
        simulator.AdvanceTo(t)
        _, impulse, touching = bob_push()
        if touching and first_touch is None:
            first_touch = t
        v_com = plant.CalcCenterOfMassTranslationalVelocityInWorld(context, [robot])[0]
        if t <= t_impact + STRIKE_WINDOW_S:
            strike.append((t, joint.get_angular_rate(context) * s.impact.length_m, v_com))
        if pending and first_touch is not None and t >= first_touch + pending[0]:
            marks.append((t - first_touch, impulse, touching, v_com))
            pending.pop(0)
        if pelvis_fallen(plant.EvalBodyPoseInWorld(context, pelvis), z0):
            print(f"(the robot fell; stopped at t = {t:.2f} s)")
            break
    print(f"{name}: strike (bob speed from the pendulum's rate, robot COM velocity)")
    for tk, v_bob, v_x in strike[::6]:
        print(f"  t = {tk:.3f} s  bob speed {abs(v_bob):.3f} m/s  robot COM v_x {v_x:+.4f} m/s")
    v_contact = max(abs(v) for _, v, _ in strike)  # the bob is fastest at the contact
    print(f"bob's momentum at contact {s.impact.mass_kg * v_contact:.2f} N s "
          f"({v_contact:.3f} m/s); first contact at t = {first_touch:.4f} s")
    print("follow-through (impulse on the robot from the contact force, W x):")
    for after, j, touching, v_x in marks:
        print(f"  {after:5.3f} s after contact: {j:+.2f} N s, "
              f"{'touching' if touching else 'apart   '}  robot COM v_x {v_x:+.3f} m/s")
    fx, _, touching = bob_push()
    phi = joint.get_angle(context)
    if touching:
        print(f"at t = {t:.2f} s the bob leans on the torso: {abs(fx):.2f} N "
              f"(static m g sin(phi) = {s.impact.mass_kg * GRAVITY * math.sin(phi):.2f} N at "
              f"phi = {math.degrees(phi):.2f} deg)")
    else:
        print(f"at t = {t:.2f} s the bob is off the torso (phi = {math.degrees(phi):.2f} deg)")
    return 0


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?",
                        help="a shipped scenario name or a YAML path (experiment_I)")
    args = parser.parse_args()
    sys.exit(main(*([args.scenario] if args.scenario else [])))

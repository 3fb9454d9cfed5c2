"""How plastic Experiment I's strike is: the bob's speed and the robot's COM velocity around it.

``python tools/impact_momentum.py [SCENARIO]`` (default ``experiment_I``) simulates the
scenario's closed loop (logic estimator, point contact) from 20 ms before the computed impact
time to 80 ms after it and prints, every 6 ms, the bob's speed (pendulum rate times length) and
the robot's COM velocity along x, then the impulse the bob received and the momentum the robot
gained.  Ground truth from the simulator: an evaluation, never a controller input.
"""

import sys

import numpy as np
from pydrake.systems.analysis import Simulator

from slopebal_drake.diagram import build_diagram
from slopebal_drake.experiments import impact_time
from slopebal_drake.scenario import load_scenario


def main(name: str = "experiment_I") -> int:
    s = load_scenario(name)
    loop = build_diagram(s)
    plant, robot = loop.plant, loop.robot_on_board.robot
    simulator = Simulator(loop.diagram)
    simulator.Initialize()
    context = plant.GetMyContextFromRoot(simulator.get_mutable_context())
    joint = plant.GetJointByName("impact_pendulum_joint")
    t_impact = impact_time(s)
    rows = []
    for t in np.arange(t_impact - 0.02, t_impact + 0.08, 0.002):
        simulator.AdvanceTo(t)
        v_com = plant.CalcCenterOfMassTranslationalVelocityInWorld(context, [robot])
        rows.append((t, joint.get_angular_rate(context) * s.impact.length_m, v_com[0]))
    for t, v_bob, v_x in rows[::3]:
        print(f"t = {t:.3f} s  bob speed {abs(v_bob):.3f} m/s  robot COM v_x {v_x:+.4f} m/s")
    mass = plant.CalcTotalMass(context, [robot])
    (_, v0, c0), (_, v1, c1) = rows[0], rows[-1]
    v_contact = max(abs(v) for _, v, _ in rows)  # the bob is fastest at the contact
    print(f"bob speed at contact {v_contact:.3f} m/s (m v = {s.impact.mass_kg * v_contact:.2f} "
          f"N s); impulse on the bob over the window {s.impact.mass_kg * (abs(v0) - abs(v1)):.2f}"
          f" N s; robot ({mass:.1f} kg) momentum change {mass * (c1 - c0):+.2f} N s")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:2]))

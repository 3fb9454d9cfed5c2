# Impact threshold vs where the bob strikes (issue 4).  The paper gives the bob (5 kg, 0.75 m,
# released at 25 deg, 1.15 m/s at 5 deg from the vertical) but not where on the torso it struck
# nor from which side.  experiment_I.yaml strikes the torso shell's front face at 0.80 m (the
# push drives the robot backward, toward the heel edge 6 cm behind the ankles); this study
# moves the strike to the shell's lowest and highest heights (the face spans 0.663-0.923 m in
# the standing posture) and to its back face (the push then drives the robot forward, toward
# the toe edge 13 cm ahead of the ankles).  The front face at 0.80 m is impact_threshold's
# bisection (impact_speed).  The controller is the experiments' (eq. 13), unchanged; the robot
# has the data sheet's springs.
# Size: 4 bisections x 2 modes x (2 bracket runs + at most 7 midpoints, 8 from behind, where
# the bracket is wider), 6 simulated s each.  Measured (README): 76 runs in 11.3 min.
name: impact_strike
description: "Largest impact speed survived vs the strike's height and side"
base: experiment_I
duration_s: 6.0
estimator_modes: [logic, always_update]
bisection:
  - name: front_h067
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {impact.target_height_m: 0.67}
  - name: front_h090
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {impact.target_height_m: 0.90}
  - name: back_h080
    parameter: impact_speed_m_s
    low: 0.2
    high: 3.5
    tolerance: 0.02
    max_iterations: 8
    set: {impact.direction: back}
  - name: back_h067
    parameter: impact_speed_m_s
    low: 0.2
    high: 3.5
    tolerance: 0.02
    max_iterations: 8
    set: {impact.direction: back, impact.target_height_m: 0.67}

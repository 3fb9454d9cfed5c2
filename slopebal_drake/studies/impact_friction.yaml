# Experiment I's impact limit vs the friction between the soles and the board: is the limit
# (0.703 m/s for logic, 0.577 for always_update on point contact at the data sheet's 1.0) a
# matter of the feet sliding?  The strike's 5.3 N s reach the robot within 0.2 s, a mean
# horizontal force of about 9 % of its weight, so a coefficient of 0.2-0.5 could let the feet
# slide where 1.0 holds them.  impact_threshold's bisection (0.2-2.5 m/s, to 0.02 m/s) at three
# coefficients, point contact.
# Size: 3 bisections x 2 modes x (2 bracket runs + at most 7 midpoints), 6 simulated s each.
name: impact_friction
description: "Largest impact speed survived vs the sole-board friction (point contact)"
base: experiment_I
duration_s: 6.0
estimator_modes: [logic, always_update]
bisection:
  - name: friction_0_2
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {board.friction: 0.2}
  - name: friction_0_35
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {board.friction: 0.35}
  - name: friction_0_5
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {board.friction: 0.5}

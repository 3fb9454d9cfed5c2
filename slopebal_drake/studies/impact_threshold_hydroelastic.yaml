# Impact threshold on the hydroelastic foot pads (issue 4's "both contact models"): the
# bisection of impact_threshold.yaml for logic and always_update, with the compliant pads
# meeting the board instead of the sole-corner spheres. Experiment I is 1.15 m/s,
# experiment_I_slow 0.64 m/s (the logic variant falls there on these pads).
# Size: per mode 2 bracket runs + at most 7 midpoints (to 0.02 m/s), 6 simulated s each
# (the hydroelastic closed loop runs at about a third of real time).
name: impact_threshold_hydroelastic
description: "Largest impact speed survived on hydroelastic pads (logic, always_update)"
base: experiment_I
duration_s: 6.0
set:
  contact: hydroelastic
estimator_modes: [logic, always_update]
bisection:
  - name: impact_speed_hydroelastic
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.0
    tolerance: 0.02
    max_iterations: 7

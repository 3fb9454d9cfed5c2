# Impact threshold with the bob taken away after the strike. The bob touches the standing robot
# 5 deg from its vertical, so in experiment_I it hangs against the torso after the strike and the
# compliant robot yields to that lean (it settles about 0.9 deg behind its initial waist pitch).
# Here the experimenter takes the bob back to its release angle 0.5 s after the computed impact
# (impact.catch; a bool field takes 0 or 1 in `set`): the bisection of impact_threshold.yaml for
# logic and always_update, on point contact and on the hydroelastic pads.
# Size: per mode and contact 2 bracket runs + at most 7 midpoints (to 0.02 m/s), 6 simulated s.
name: impact_threshold_caught
description: "Largest impact speed survived with the bob taken away 0.5 s after the strike"
base: experiment_I
duration_s: 6.0
set:
  impact.catch: 1
  impact.catch_delay_s: 0.5
estimator_modes: [logic, always_update]
bisection:
  - name: caught_point  # the bracket of impact_threshold.yaml: the same midpoints
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
  - name: caught_hydroelastic
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.0
    tolerance: 0.02
    max_iterations: 7
    set:  # the bracket of impact_threshold_hydroelastic.yaml
      contact: hydroelastic

# Experiment I at the paper's impact (1.15 m/s) on the series-elastic robot with every spring
# 16x the data sheet's (legs and waist 16 x 395.46, arms 16 x 120 N m/rad): a what-if, not
# COMAN. With the data sheet's springs both variants fall at this speed; the impact_springs
# study puts the logic variant's limit at 0.703 m/s there, 1.152 m/s at 8x and 1.188 m/s at 16x,
# always_update's at 0.577 and 0.865 m/s (README, Experiment I). Otherwise as experiment_I.yaml.
# The same impact is run once per estimator mode.
name: experiment_I_stiff_springs
description: "Experiment I at the paper's 1.15 m/s with every spring 16x the data sheet's (what-if)"
duration_s: 6.0
seed: 1
spring_scale: {legs: 16.0, waist: 16.0, arms: 16.0}
compare_estimator_modes: [logic, always_update]
impact:
  enabled: true
  mass_kg: 5.0
  length_m: 0.75
  release_angle_deg: 25.0
  impact_angle_deg: 5.0
  target_height_m: 0.80
  direction: front
  release_time_s: 1.0
  # The bob touches the standing robot 5 deg from its vertical, so after the strike it hangs
  # against the torso (and the robot yields to it). catch: true takes it back to its release
  # angle catch_delay_s after the strike (the impact_threshold_caught study).
  catch: false
# Controller: the experiments' configuration (eq. 13, see experiment_I.yaml).
controller:
  compliant: false
  K_d: [225.0, 400.0]
  B_d: [135.0, 120.0]

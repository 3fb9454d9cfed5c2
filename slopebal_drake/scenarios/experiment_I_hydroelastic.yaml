# Experiment I (paper Sec. III-A) on the hydroelastic foot pads: as experiment_I.yaml (the
# paper's 1.15 m/s impact, logic vs always_update) but with the compliant pads meeting the board
# instead of the sole-corner spheres; `slopebal run experiment_I --contact hydroelastic` is the
# same run. The base of the impact_threshold_hydroelastic study.
name: experiment_I_hydroelastic
description: "Experiment I on the hydroelastic foot pads"
duration_s: 6.0
seed: 1
contact: hydroelastic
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
# Controller: the experiments' configuration (eq. 13, see experiment_I.yaml).
controller:
  compliant: false
  K_d: [225.0, 400.0]
  B_d: [135.0, 120.0]

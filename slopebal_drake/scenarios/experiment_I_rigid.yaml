# Experiment I at the paper's impact (1.15 m/s) on the rigid robot variant (no joint springs).
# On the default series-elastic robot both variants fall at this speed: its joints deflect under
# gravity while eq. (13) and the IK take the robot as rigid, so it rests with its COM 1.2 cm
# behind the ankles (0.1 cm on the rigid robot), nearer the heel edge the push drives it to
# (README, Experiment I; tools/impact_rest_margin.py). Otherwise as experiment_I.yaml.
# The same impact is run once per estimator mode.
name: experiment_I_rigid
description: "Experiment I at the paper's 1.15 m/s on the rigid robot variant"
duration_s: 6.0
seed: 1
robot_variant: rigid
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

# Experiment I (paper Sec. III-A): impact on flat ground, with and without the logic.
# A 5 kg bob on a 0.75 m pendulum, released from rest at 25 deg, strikes the torso at 5 deg from
# the vertical (about 1.15 m/s). The same impact is run once per estimator mode.
name: experiment_I
description: "Impact on flat ground: logic-based estimation vs always_update (paper Fig. 7, 8)"
duration_s: 6.0
seed: 1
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
# Controller: the paper's stiff-robot admittance (eq. 13) with a stiffer sagittal virtual spring
# and damper (K_d^y = 400 N m/rad, B_d^y = 120 N m s/rad, damping ratio about 0.96 with
# I = 9.8 kg m^2, the paper's being 0.76). With the paper's printed combination (eq. 12,
# K_d^y = 110, B_d^y = 50, identified K_s) the loop is unstable on this robot and in the reduced
# model; eq. (13) with K_d^y = 110 or 250 leaves the compliant robot too soft statically (see the
# README, "Stability at the paper's gains"). experiment_II_paper_gains.yaml runs the paper's
# combination.
controller:
  compliant: false
  K_d: [225.0, 400.0]
  B_d: [135.0, 120.0]

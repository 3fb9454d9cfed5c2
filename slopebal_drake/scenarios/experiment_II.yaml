# Experiment II (paper Sec. III-B): a changing slope leaning the robot backward.
# Board pitch alpha_y(t) = -7 + 7 cos(2 pi t / 2.8) deg: from 0 to -14 deg and back (toes up),
# 14 deg peak to peak, period 2.8 s; 4.5 periods after the 1.4 s ramp-in.
name: experiment_II
description: "Changing slope, 14 deg peak to peak at 2.8 s, leaning backward (paper Fig. 9-11)"
duration_s: 15.0
seed: 2
board:
  start_s: 1.0
  ramp_in_s: 1.4
  pitch:
    offset_deg: -7.0
    sinusoids:
      - {amplitude_deg: 7.0, period_s: 2.8, phase_deg: 90.0}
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

# Experiment III (paper Sec. III-C): the surfboard, pitch and roll at once, with a bottle
# standing on a tray on the waist. Pitch 14 deg peak to peak at 2.8 s, roll 10 deg peak to peak
# at 3.3 s (incommensurate with the pitch period over the run).
name: experiment_III
description: "Surfboard: pitch 14 deg p-p at 2.8 s and roll 10 deg p-p at 3.3 s, bottle on the waist"
duration_s: 15.0
seed: 3
board:
  start_s: 1.0
  ramp_in_s: 1.4
  pitch:
    sinusoids:
      - {amplitude_deg: 7.0, period_s: 2.8, phase_deg: 0.0}
  roll:
    sinusoids:
      - {amplitude_deg: 5.0, period_s: 3.3, phase_deg: 0.0}
bottle:
  enabled: true
  mass_kg: 0.5
  height_m: 0.20
  radius_m: 0.035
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

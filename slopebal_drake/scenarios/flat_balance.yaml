# Standing on the flat board with the full controller (no disturbance).
name: flat_balance
description: "Standing on the flat board under the balance controller"
duration_s: 5.0
seed: 0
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

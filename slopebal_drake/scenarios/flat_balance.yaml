# Standing on the flat board with the full controller (no disturbance).
name: flat_balance
description: "Standing on the flat board under the balance controller"
duration_s: 5.0
seed: 0
# Controller: the paper's stiff-robot admittance (eq. 13) with a stiffer sagittal virtual spring.
# With the paper's printed combination (eq. 12, K_d^y = 110, B_d^y = 50, identified K_s) the
# loop is unstable on this robot and in the reduced model (README: "Stability at the paper's
# gains"); experiment_II_paper_gains.yaml runs that combination.
controller:
  compliant: false
  K_d: [225.0, 250.0]
  B_d: [135.0, 80.0]

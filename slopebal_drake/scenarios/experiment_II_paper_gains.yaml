# Experiment II with the paper's printed controller: eq. (12) for the compliant robot, the
# identified K_s, K_d = (225, 110) N m/rad, B_d = (135, 50) N m s/rad. On this simulated robot
# the loop is unstable (the README's stability section has the numbers); this file reproduces it.
name: experiment_II_paper_gains
description: "Experiment II with the paper's printed gains and eq. (12): shows the instability"
duration_s: 15.0
seed: 2
board:
  start_s: 1.0
  ramp_in_s: 1.4
  pitch:
    offset_deg: -7.0
    sinusoids:
      - {amplitude_deg: 7.0, period_s: 2.8, phase_deg: 90.0}
controller:
  compliant: true
  K_d: [225.0, 110.0]
  B_d: [135.0, 50.0]

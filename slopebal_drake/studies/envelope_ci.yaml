# Small twin of envelope.yaml for the test suite: 2 x 2 pitch grid and 2 constant slopes, two
# modes, 1 simulated second with the board starting at once (12 runs).
name: envelope_ci
description: "envelope.yaml, tiny: for tests"
base: experiment_II
duration_s: 1.0
set:
  board.start_s: 0.1
  board.ramp_in_s: 0.2
estimator_modes: [logic, none]
grid:
  - name: pitch_sine
    set:
      board.pitch.sinusoids[0].phase_deg: 90.0
    axes:
      - name: p2p_deg
        values: [4, 14]
        paths: ["board.pitch.sinusoids[0].amplitude_deg", board.pitch.offset_deg]
        scales: [0.5, -0.5]
      - name: period_s
        values: [0.5, 1.0]
        paths: ["board.pitch.sinusoids[0].period_s"]
  - name: ramp_pitch
    set:
      board.pitch.offset_deg: 0.0
      board.pitch.sinusoids[0].amplitude_deg: 0.0
      board.pitch.ramp_rate_deg_s: 20.0
    axes:
      - name: slope_deg
        values: [6, 12]
        paths: [board.pitch.ramp_to_deg]

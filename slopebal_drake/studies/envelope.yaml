# Balance envelope (issue 7, study 1): where each estimator mode stops holding the robot.
# Board pitch (and, separately, roll) follows Experiment II's form scaled: the angle goes from 0
# to -p2p and back, -p2p/2 + p2p/2 cos(2 pi t / period), after the 1.4 s ramp-in; the paper's
# Experiment II (14 deg, 2.8 s) lies inside the grid. A third family ramps the board to a
# constant pitch and holds it: the largest slope each mode holds.
# Tables and figures per family: <family>_summary.csv, heatmaps <family>_<metric>.png (one panel
# per mode), <family>_largest_held.png; every run in runs.csv.
# Size: 2 x 36 x 5 + 7 x 5 = 395 runs of 14 simulated s.
name: envelope
description: "Board pitch and roll p2p amplitude x period, and constant slopes, per estimator mode"
base: experiment_II
duration_s: 14.0
estimator_modes: [logic, always_update, none, imu_pi, cop_integral]
grid:
  - name: pitch_sine
    set:
      board.pitch.sinusoids[0].phase_deg: 90.0
    axes:
      - name: p2p_deg
        values: [4, 8, 12, 16, 20, 24]
        paths: ["board.pitch.sinusoids[0].amplitude_deg", board.pitch.offset_deg]
        scales: [0.5, -0.5]
      - name: period_s
        values: [1, 2, 3, 4, 5, 6]
        paths: ["board.pitch.sinusoids[0].period_s"]
  - name: roll_sine
    set:
      board.pitch.offset_deg: 0.0
      board.pitch.sinusoids[0].amplitude_deg: 0.0
      board.roll.sinusoids[0].phase_deg: 90.0
    axes:
      - name: p2p_deg
        values: [4, 8, 12, 16, 20, 24]
        paths: ["board.roll.sinusoids[0].amplitude_deg", board.roll.offset_deg]
        scales: [0.5, -0.5]
      - name: period_s
        values: [1, 2, 3, 4, 5, 6]
        paths: ["board.roll.sinusoids[0].period_s"]
  - name: ramp_pitch
    set:
      board.pitch.offset_deg: 0.0
      board.pitch.sinusoids[0].amplitude_deg: 0.0
      board.pitch.ramp_rate_deg_s: 4.0
    axes:
      - name: slope_deg
        values: [4, 8, 12, 16, 20, 24, 28]
        paths: [board.pitch.ramp_to_deg]

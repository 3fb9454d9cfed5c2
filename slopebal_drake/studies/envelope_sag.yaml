# The balance envelope's pitch families with spring-sag compensation (controller.sag_compensation,
# not the paper's controller; docs/experiment_I.md, "Taking the sag out instead"): is the
# logic's liability on fast pitch the robot's resting COP?  In `envelope` the logic variant
# holds only 4 / 12 deg p2p at 1 / 2 s periods where always_update holds 16 / 24: the robot
# rests with its F/T COP 1.3 cm behind the ankles, 1.7 cm inside the firm region's rear bound
# (-3 cm), the board's swing takes the COP past that bound, the gate closes and the estimate
# freezes while the slope keeps changing.  With the sag taken out the COP rests at -0.14 cm,
# 2.9 cm inside the bound (docs/stability.md), so the gate should close later and the logic's
# envelope widen on fast pitch; always_update, which has no gate, is the control.  The filter
# (tau_c 1 s) is not fully in when the board starts moving (1.0 s, ramp-in 1.4 s), as in
# impact_sag.  Same grid as envelope's pitch_sine and ramp_pitch families.
# Size: (36 + 7) x 2 = 86 runs of 14 simulated s.
name: envelope_sag
description: "Board pitch p2p amplitude x period, and constant slopes, with spring-sag compensation"
base: experiment_II
duration_s: 14.0
estimator_modes: [logic, always_update]
set: {controller.sag_compensation.enabled: 1}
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
  - name: ramp_pitch
    set:
      board.pitch.offset_deg: 0.0
      board.pitch.sinusoids[0].amplitude_deg: 0.0
      board.pitch.ramp_rate_deg_s: 4.0
    axes:
      - name: slope_deg
        values: [4, 8, 12, 16, 20, 24, 28]
        paths: [board.pitch.ramp_to_deg]

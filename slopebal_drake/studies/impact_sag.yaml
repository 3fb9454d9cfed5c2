# Experiment I's impact limit with spring-sag compensation (controller.sag_compensation, not
# the paper's controller): does the limit rise as the rest-margin explanation predicts?  On the
# data sheet's springs the robot rests with its COM 1.33 cm behind the ankles (4.7 cm from the
# heel edge) because the series-elastic joints sag under gravity while the IK takes them as
# rigid; the limit has been 15.1 1/s times that margin (0.703 m/s, logic).  Compensating the
# low-passed measured deflection puts the static link angles where the IK asks, so the COM
# should rest where the controller commands it (0.4 cm behind the ankles: 5.6 cm, about
# 0.85 m/s at the same rate).  impact_threshold's bisection (0.2-2.5 m/s, to 0.02 m/s) at three
# low-pass time constants and at half the gain, point contact, and at 1 s on the hydroelastic
# pads (limits without it: 0.523 logic, 0.453 always_update); and at 4 and 8 s, the slower
# filters that give back the sway damping the 1 s one takes (docs/stability.md).
# Size: 7 bisections x 2 modes x (2 bracket runs + at most 7 midpoints), 6 simulated s each.
name: impact_sag
description: "Largest impact speed survived with spring-sag compensation"
base: experiment_I
duration_s: 6.0
estimator_modes: [logic, always_update]
set: {controller.sag_compensation.enabled: 1}
bisection:
  - name: tau_0_5
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {controller.sag_compensation.time_constant_s: 0.5}
  - name: tau_1
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {controller.sag_compensation.time_constant_s: 1.0}
  - name: tau_2
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {controller.sag_compensation.time_constant_s: 2.0}
  - name: tau_4
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {controller.sag_compensation.time_constant_s: 4.0}
  - name: tau_8
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {controller.sag_compensation.time_constant_s: 8.0}
  - name: tau_1_gain_0_5
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {controller.sag_compensation.time_constant_s: 1.0, controller.sag_compensation.gain: 0.5}
  - name: pads_tau_1
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {controller.sag_compensation.time_constant_s: 1.0, contact: hydroelastic}

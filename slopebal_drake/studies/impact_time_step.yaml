# Is Experiment I's impact limit converged in the plant's time step?  The shipped scenarios
# step the plant (SAP, point contact) at 1 ms, the controller's period T; the bob's strike and
# the heel-edge rocking it causes are the fastest events in the project.  This study repeats
# impact_threshold's point-contact bisection with the plant at 0.5 ms and 0.25 ms (the
# controller keeps T = 1 ms) for both variants, and the same on the hydroelastic
# pads (impact_threshold_hydroelastic's bracket, 0.2-2.0 m/s, so the midpoints are the same).
# A limit that moves by more than a bisection step (0.018 m/s on point contact, 0.014 on the
# pads) would say the 1 ms numbers are not converged.  Measured (README): on point contact the
# limits do not move; on the pads they move by one step, either way.
# Size: 4 bisections x 2 modes x (2 bracket runs + at most 7 midpoints), 6 simulated s each.
name: impact_time_step
description: "Largest impact speed survived vs the plant's time step"
base: experiment_I
duration_s: 6.0
estimator_modes: [logic, always_update]
bisection:
  - name: dt_0_5ms
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {time_step_s: 0.0005}
  - name: dt_0_25ms
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {time_step_s: 0.00025}
  - name: pads_dt_0_5ms
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.0
    tolerance: 0.02
    max_iterations: 7
    set: {contact: hydroelastic, time_step_s: 0.0005}
  - name: pads_dt_0_25ms
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.0
    tolerance: 0.02
    max_iterations: 7
    set: {contact: hydroelastic, time_step_s: 0.00025}

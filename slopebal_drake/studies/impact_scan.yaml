# Impact speed on a fine grid (no bisection): is survival one threshold per mode? The bisections
# of impact_threshold, impact_threshold_hydroelastic and impact_threshold_caught assume that a
# mode survives every speed below its limit and none above; a bisection cannot see a speed that
# falls below the limit or one that holds above it. Here every speed of a grid is run, for the
# two modes of the paper's contrast: point contact (0.02 m/s steps), the hydroelastic pads with
# the bob left hanging (0.01 m/s) and with it taken away 0.5 s after the strike (0.01 m/s).
# Result: <family>_summary.csv (largest_held: the largest speed held with every smaller one
# held too; held_above_first_fall: speeds held above the first fall), <family>_success.png,
# <family>_recovery_time_s.png, _settling_time_s.png, _sway_iae_deg_s.png and the other curves,
# runs.csv (per run: fell, fall time, estimate error, recovery and settling times, sway IAE).
# Size: (26 + 21 + 21) speeds x 2 modes = 136 runs of 6 simulated s.
name: impact_scan
description: "Impact speed on a fine grid per contact model: one survival threshold per mode?"
base: experiment_I
duration_s: 6.0
estimator_modes: [logic, always_update]
grid:
  - name: point
    axes:
      - name: impact_speed_m_s
        values: [0.40, 0.42, 0.44, 0.46, 0.48, 0.50, 0.52, 0.54, 0.56, 0.58, 0.60, 0.62, 0.64,
                 0.66, 0.68, 0.70, 0.72, 0.74, 0.76, 0.78, 0.80, 0.82, 0.84, 0.86, 0.88, 0.90]
        paths: [impact_speed_m_s]
  - name: pads
    set:
      contact: hydroelastic
    axes:
      - name: impact_speed_m_s
        values: [0.40, 0.41, 0.42, 0.43, 0.44, 0.45, 0.46, 0.47, 0.48, 0.49, 0.50, 0.51, 0.52,
                 0.53, 0.54, 0.55, 0.56, 0.57, 0.58, 0.59, 0.60]
        paths: [impact_speed_m_s]
  - name: pads_caught
    set:
      contact: hydroelastic
      impact.catch: 1.0
      impact.catch_delay_s: 0.5
    axes:
      - name: impact_speed_m_s
        values: [0.40, 0.41, 0.42, 0.43, 0.44, 0.45, 0.46, 0.47, 0.48, 0.49, 0.50, 0.51, 0.52,
                 0.53, 0.54, 0.55, 0.56, 0.57, 0.58, 0.59, 0.60]
        paths: [impact_speed_m_s]

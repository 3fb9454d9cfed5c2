# Small twin of impact_threshold.yaml for the test suite: two modes, the bracket and one
# midpoint each (6 runs of 1 simulated second, the bob released at once).
name: impact_threshold_ci
description: "impact_threshold.yaml, tiny: for tests"
base: experiment_I
duration_s: 1.0
set:
  impact.release_time_s: 0.05
estimator_modes: [logic, none]
bisection:
  - name: impact_speed
    parameter: impact_speed_m_s
    low: 0.3
    high: 3.0
    tolerance: 0.1
    max_iterations: 1

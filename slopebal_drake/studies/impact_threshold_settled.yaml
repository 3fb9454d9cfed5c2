# impact_threshold for logic and always_update with the bob released at 3.0 s instead of
# experiment_I's 1.0 s. At 1.0 s the robot is still in the closed loop's start-up transient (its
# waist pitch averages -1.42 deg over the 0.2 s before the strike, against -1.59 deg settled by
# about 2.5 s): does where the robot is in that transient set the thresholds? Result:
# thresholds.csv (docs/studies/impact_threshold_settled/; docs/experiment_I.md).
# Size: per mode 2 bracket runs + at most 7 midpoints (to 0.02 m/s), 8 simulated s each.
name: impact_threshold_settled
description: "impact_threshold, logic and always_update, the bob released at 3.0 s (settled)"
base: experiment_I
duration_s: 8.0
set:
  impact.release_time_s: 3.0
estimator_modes: [logic, always_update]
bisection:
  - name: impact_speed
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7

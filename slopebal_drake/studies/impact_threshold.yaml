# Impact threshold (issue 7, study 2): the largest pendulum impact speed each estimator mode
# survives on flat ground (Experiment I's 5 kg bob on 0.75 m, striking the torso at 5 deg from
# the vertical), by bisection on the speed at impact; the speed sets the release angle
# (v = sqrt(2 g L (cos 5 deg - cos release))). Experiment I is 1.15 m/s, experiment_I_slow
# 0.64 m/s. Result: thresholds.csv and thresholds.png (plus runs.csv).
# Size: per mode 2 bracket runs + at most 7 midpoints (to 0.02 m/s), 6 simulated s each.
name: impact_threshold
description: "Largest pendulum impact speed survived, per estimator mode (bisection)"
base: experiment_I
duration_s: 6.0
estimator_modes: [logic, always_update, none, imu_pi, cop_integral]
bisection:
  - name: impact_speed
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7

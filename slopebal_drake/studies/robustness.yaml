# Robustness (issue 7, study 3): Experiment II with an imperfect robot, Monte Carlo, seeded.
# Per sample (numpy default_rng([seed, i])): F/T force and torque noise, F/T force bias per
# axis, IMU roll/pitch bias and noise, the controller's model mass off by +-20 %
# (controller.mass_error), its K_s off by +-30 % per axis (K_s_error_x/y; note that eq. (13),
# which the experiments use, does not use K_s), and a sensing latency of 1 to 5 ms
# (sensors.latency_s). The sensor noise streams are seeded with seed + i.
# Result: monte_carlo_summary.csv (success rate, metric mean/std/percentiles per mode),
# monte_carlo.png, runs.csv. Size: 50 samples x 5 modes, 15 simulated s each. Sample i does not
# depend on the sample count: raise `samples` and re-run the sweep into the same folder to add
# samples; the finished ones are kept.
name: robustness
description: "Experiment II under sensor noise/bias, model errors and latency (Monte Carlo)"
base: experiment_II
estimator_modes: [logic, always_update, none, imu_pi, cop_integral]
monte_carlo:
  samples: 50
  seed: 7
  parameters:
    - {path: sensors.ft_force_std_n, kind: uniform, low: 0.0, high: 2.0}
    - {path: sensors.ft_torque_std_nm, kind: uniform, low: 0.0, high: 0.2}
    - {path: "sensors.ft_force_bias_n[0]", kind: uniform, low: -3.0, high: 3.0}
    - {path: "sensors.ft_force_bias_n[1]", kind: uniform, low: -3.0, high: 3.0}
    - {path: "sensors.ft_force_bias_n[2]", kind: uniform, low: -5.0, high: 5.0}
    - {path: "sensors.imu_bias_rad[0]", kind: uniform, low: -0.02, high: 0.02}
    - {path: "sensors.imu_bias_rad[1]", kind: uniform, low: -0.02, high: 0.02}
    - {path: sensors.imu_angle_std_rad, kind: uniform, low: 0.0, high: 0.005}
    - {path: controller.mass_error, kind: uniform, low: -0.2, high: 0.2}
    - {path: K_s_error_x, kind: uniform, low: -0.3, high: 0.3}
    - {path: K_s_error_y, kind: uniform, low: -0.3, high: 0.3}
    - {path: sensors.latency_s, kind: choice, values: [0.001, 0.002, 0.003, 0.004, 0.005]}

# Small twin of robustness.yaml for the test suite: 3 samples, logic only, 1 simulated second
# with the board starting at once.
name: robustness_ci
description: "robustness.yaml, tiny: for tests"
base: experiment_II
estimator_modes: [logic]
duration_s: 1.0
set:
  board.start_s: 0.1
  board.ramp_in_s: 0.2
monte_carlo:
  samples: 3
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

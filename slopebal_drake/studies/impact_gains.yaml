# Impact threshold vs the sagittal admittance gains (issue 4): is the paper's 1.15 m/s impact
# survivable by this controller at some K_d^y, B_d^y, and does the paper's contrast (logic
# recovers, always_update falls) appear there? The experiments' configuration (eq. 13,
# K_d = (225, 400), B_d = (135, 120)) is the first bisection; the others change only the
# sagittal pair (the lateral one stays 225 / 135). The scenario files are not changed by this
# study. Bisection on the speed at impact as in impact_threshold.yaml.
# The last bisection runs the experiments' gains on the rigid robot variant instead.
# Size: 5 bisections x 2 modes x (2 bracket runs + at most 7 midpoints), 6 simulated s each.
name: impact_gains
description: "Largest impact speed survived vs the sagittal K_d, B_d (logic, always_update)"
base: experiment_I
duration_s: 6.0
estimator_modes: [logic, always_update]
bisection:
  - name: Kd400_Bd120
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.0
    tolerance: 0.02
    max_iterations: 7
    set:
      "controller.K_d[1]": 400.0
      "controller.B_d[1]": 120.0
  - name: Kd400_Bd240
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.0
    tolerance: 0.02
    max_iterations: 7
    set:
      "controller.K_d[1]": 400.0
      "controller.B_d[1]": 240.0
  - name: Kd600_Bd120
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.0
    tolerance: 0.02
    max_iterations: 7
    set:
      "controller.K_d[1]": 600.0
      "controller.B_d[1]": 120.0
  - name: Kd600_Bd240
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.0
    tolerance: 0.02
    max_iterations: 7
    set:
      "controller.K_d[1]": 600.0
      "controller.B_d[1]": 240.0
  # The experiments' gains on the rigid robot variant (no joint springs), for comparison.
  - name: rigid_Kd400_Bd120
    base: experiment_I_rigid
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.0
    tolerance: 0.02
    max_iterations: 7

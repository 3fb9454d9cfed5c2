# Impact threshold vs the stiffness of the series-elastic springs (issue 4): how stiff would
# this robot's joints have to be for the paper's 1.15 m/s impact, and which springs matter?
# A what-if on the model, not a change of it: the data sheet's COMAN (scale 1, 395.46 N m/rad
# in the legs and waist, 120 in the arms) is the default robot, and the scenario files keep it.
# Each bisection multiplies the springs of the groups it names (spring_scale.legs: hip pitch,
# knee, ankle pitch; .waist: waist pitch and yaw; .arms: shoulder pitch and roll, elbow).
# The controller is the experiments' (eq. 13, K_d = (225, 400), B_d = (135, 120)), unchanged.
# Bisection on the speed at impact as in impact_threshold.yaml.
# Size: 9 bisections x 2 modes x (2 bracket runs + at most 7 midpoints), 6 simulated s each.
name: impact_springs
description: "Largest impact speed survived vs the series-elastic springs' stiffness"
base: experiment_I
duration_s: 6.0
estimator_modes: [logic, always_update]
bisection:
  - name: all_x1
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
  - name: all_x2
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {spring_scale.legs: 2.0, spring_scale.waist: 2.0, spring_scale.arms: 2.0}
  - name: all_x4
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {spring_scale.legs: 4.0, spring_scale.waist: 4.0, spring_scale.arms: 4.0}
  - name: all_x8
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {spring_scale.legs: 8.0, spring_scale.waist: 8.0, spring_scale.arms: 8.0}
  - name: all_x16
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {spring_scale.legs: 16.0, spring_scale.waist: 16.0, spring_scale.arms: 16.0}
  # One group at a time, at the largest scale, and the legs with the waist.
  - name: legs_x16
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {spring_scale.legs: 16.0}
  - name: waist_x16
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {spring_scale.waist: 16.0}
  - name: legs_waist_x8
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {spring_scale.legs: 8.0, spring_scale.waist: 8.0}
  # Every spring 16x on the hydroelastic foot pads (point contact above).
  - name: pads_all_x16
    parameter: impact_speed_m_s
    low: 0.2
    high: 2.5
    tolerance: 0.02
    max_iterations: 7
    set: {contact: hydroelastic, spring_scale.legs: 16.0, spring_scale.waist: 16.0,
          spring_scale.arms: 16.0}

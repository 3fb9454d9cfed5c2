# flat_balance on the rigid robot variant (no joint springs): the robot for which the stiff
# formula (13) is exact, so the closed loop should replicate the virtual spring-damper of
# eq. (4). Used by the stability analysis to check eq. (5) on the full robot.
name: flat_balance_rigid
description: "Standing on the flat board under the balance controller, rigid robot variant"
duration_s: 5.0
seed: 0
robot_variant: rigid
# Controller: the experiments' configuration (eq. 13, see flat_balance.yaml).
controller:
  compliant: false
  K_d: [225.0, 400.0]
  B_d: [135.0, 120.0]

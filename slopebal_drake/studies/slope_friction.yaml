# Experiment II vs the friction between the soles and the board.  The shipped scenarios take
# the data sheet's Gazebo coefficient, 1.0; a real board may be far more slippery.  A rigid
# body at rest on a plane tilted by theta slides once mu < tan(theta): 0.249 at Experiment II's
# 14 deg peak (the board's motion and the robot's sway ask a little more).  Where does the
# balancing robot start to slide (max_foot_slip_m), and does it still stand?  The axis is harder
# at smaller values: the summary gives the smallest coefficient held with every larger one.
# Size: 10 runs of Experiment II (15 s).
name: slope_friction
description: "Experiment II vs the sole-board friction coefficient"
base: experiment_II
estimator_modes: [logic]
grid:
  - name: friction
    axes:
      - {name: friction, values: [0.15, 0.2, 0.22, 0.24, 0.26, 0.28, 0.3, 0.35, 0.5, 1.0],
         paths: ["board.friction"], harder: smaller}

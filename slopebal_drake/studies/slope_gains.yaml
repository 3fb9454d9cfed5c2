# Experiment II vs the sagittal admittance gains (issue 4).  The paper's robot swings more on the
# moving board than this model does (paper: COP (-0.04, 0.11) m, waist pitch (-7, 3) deg; model:
# (-0.024, 0.021) m, (-2.08, 1.01) deg).  The experiments run eq. (13) with K_d^y = 400 N m/rad,
# B_d^y = 120 N m s/rad, stiffer than the paper's printed 110 / 50 (which are unstable with
# eq. (12), README "Stability at the paper's gains").  Does a softer sagittal virtual spring,
# down to the paper's, make the model swing as much as the paper's robot, and does it still
# stand?  The lateral pair, the estimator (logic) and the robot are the experiments'.
# Size: 6 x 3 = 18 runs of Experiment II (15 s).
name: slope_gains
description: "Experiment II vs the sagittal K_d, B_d (eq. 13)"
base: experiment_II
estimator_modes: [logic]
grid:
  - name: sagittal_gains
    axes:
      - {name: K_d_y, values: [110, 150, 200, 250, 300, 400], paths: ["controller.K_d[1]"]}
      - {name: B_d_y, values: [50, 80, 120], paths: ["controller.B_d[1]"]}

# The fixed study behind the sweep's parallel speed-up figure (issue 7: two workers must finish
# a fixed study at least 1.7x faster than one). `python benchmarks/sweep_speedup.py --out DIR`
# runs it with 1 worker and with 2 in alternating rounds (--repeats, 3), each into a fresh
# folder, cluster start-up included. Ten runs of Experiment II's board motion at 4 to 13 deg
# peak to peak (the logic estimator holds all of them, so every run simulates the same 4 s),
# logic estimator only.
name: speedup
description: "Fixed 10-run study for measuring the sweep's parallel speed-up"
base: experiment_II
duration_s: 4.0
estimator_modes: [logic]
grid:
  - name: pitch_sine
    set:
      board.pitch.sinusoids[0].phase_deg: 90.0
    axes:
      - name: p2p_deg
        values: [4, 5, 6, 7, 8, 9, 10, 11, 12, 13]
        paths: ["board.pitch.sinusoids[0].amplitude_deg", board.pitch.offset_deg]
        scales: [0.5, -0.5]

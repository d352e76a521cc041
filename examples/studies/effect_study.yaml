# The measured effect of the weak-subspace stage (benchmarks/effect_study.py) as a study: for each
# machine (Trijoint 900H with the suggested unmodelled errors: guide bow 8 um, waviness 1.5 um at
# 200 mm, drive error 1 um at 25 mm) the 99-pin plate (2 um) is calibrated by plain Gauss-Newton and
# by the modified calibration (k = 2, m_it = 3, objectives mean_abs + max_abs, NSGA-II), and the
# variant is chosen by one of three rules:
#   lines   selection:straightness on 3 + 3 straight lines (0.5 um, a laser straightness measurement)
#   grid2   selection:max_abs on a second 15 x 12 grid (2 um)
#   norms   the knee of the calibration norms alone (no selection data)
# Scored on a noise-free 30 x 25 grid of the true machine: validation_max (the chosen variant)
# against validation_max_gauss_newton (plain Gauss-Newton); negative differences are gains.
# 12 machines x 3 rules = 36 modified calibrations.  (The benchmark's oracles and its test-line
# straightness are not study metrics; its noise seeds differ, and its held-out max is over each
# coordinate, this one over the length of each pose's position error.)
#
#   mechcal study examples/studies/effect_study.yaml
description: weak-subspace stage, selection rules, 12 machines with unmodelled errors

pipeline:                          # inline: a pipeline with the subspace stage
  mechanism: {name: trijoint_900h}
  weights:
    sigma: {xV: 0.002, yV: 0.002}
  subspace:
    iterations: 3
    free_directions: 2
    freed: all
    bound_factor: 3.0
    objectives:
      - {name: mean_abs, weight: 1.0}
      - {name: max_abs, weight: 1.0}
    optimizer: {name: nsga2, population: 40, evaluations: 2000, seed: 1}
    select: knee

simulate:
  targets: pin_plate
  noise: 2um
  unmodelled: suggested
  validation: {targets: grid, nx: 30, ny: 25}

axes:
  rule:
    zip:
      subspace.select: ["selection:straightness", "selection:max_abs", knee]
      simulate.selection:
        - {targets: lines, lines_h: 3, lines_v: 3, line_points: 40, noise: 0.5um}
        - {targets: grid, nx: 15, ny: 12, noise: 2um}
        - null
    labels: [lines, grid2, norms]
  machine:                         # machine k: noise seeds 1000 k + 1 (plate), + 2 (selection)
    zip:
      simulate.machine_seed: {range: [1, 13]}
      simulate.seed: [1001, 2001, 3001, 4001, 5001, 6001, 7001, 8001, 9001, 10001, 11001, 12001]
      simulate.selection.seed: [1002, 2002, 3002, 4002, 5002, 6002, 7002, 8002, 9002, 10002, 11002, 12002]
      subspace.optimizer.seed: {range: [1, 13]}
    labels: {range: [1, 13]}

metrics: [validation_max, validation_max_gauss_newton, validation_rms, validation_rms_gauss_newton,
          sigma_hat, verdict, run_time]

# How the accuracy of a Trijoint 900H calibration grows with the number of poses and falls with
# the probing noise: 20 machines x 2 noise levels x 5 pose counts = 200 cases.  Each case draws a
# machine (manufacturing errors from machine_seed), measures it at `count` random targets over the
# plate (targets and noise from the machine's own noise seed) with the case's noise level,
# calibrates all 10 parameters (weights matched to the noise), and measures the calibrated
# model's positioning error on a 30 x 30 grid of the true machine.
#
#   mechcal study examples/studies/accuracy_grid.yaml            # LocalCluster, 2 workers
#   mechcal study examples/studies/accuracy_grid.yaml --in-process
description: Trijoint 900H, accuracy over machines, noise levels and pose counts

pipeline: trijoint_pipeline.yaml

simulate:
  targets: random                 # uniform over the pin plate's rectangle, from the stream [seed, 1]
  validation: {targets: grid, nx: 30, ny: 30}

axes:
  machine:                                         # 20 machines, each with its own targets and noise
    zip:
      simulate.machine_seed: {range: [1, 21]}
      simulate.seed: {range: [101, 121]}
    labels: {range: [1, 21]}
  noise:                                           # the noise and the weights that state it
    zip:
      simulate.noise: [1um, 2um]
      weights.sigma.xV: [0.001, 0.002]
      weights.sigma.yV: [0.001, 0.002]
    labels: [1um, 2um]
  simulate.count: [20, 40, 80, 160, 320]

metrics: [validation_rms, validation_max, validation_rms_nominal, parameter_error_over_sigma,
          parameter_error_max_over_sigma, predicted_validation_rms, calibrability, rank, sigma_hat,
          verdict, run_time]

# The accuracy benchmark (benchmarks/accuracy.py) as a study: five machines calibrated from the
# 99-pin plate with 2 um probing noise (noise seeds 101-105 as there), scored against the truth:
# |d - d_true| / std_error and the positioning error over a 50 x 50 grid inside the plate
# (the plate shrunk by 1 %) on the true machine.
#
#   mechcal study examples/studies/accuracy.yaml --in-process
description: Trijoint 900H, pin plate, 2 um, accuracy against the truth (benchmarks/accuracy.py)

pipeline: trijoint_pipeline.yaml

simulate:
  targets: pin_plate
  noise: 2um
  validation: {targets: grid, nx: 50, ny: 50, x: [-544.5, 544.5], y: [-445.5, 445.5]}

axes:
  case:                             # machine seed k with noise seed 100 + k
    zip:
      simulate.machine_seed: [1, 2, 3, 4, 5]
      simulate.seed: [101, 102, 103, 104, 105]
    labels: [1, 2, 3, 4, 5]

metrics: [parameter_error_max_over_sigma, parameter_error_over_sigma, validation_rms, validation_max,
          predicted_validation_rms, sigma_hat, parameter_error, std_error, verdict, run_time]

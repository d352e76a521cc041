# The Monte Carlo check of benchmarks/accuracy.py as a study: one machine (machine seed 42), its
# 99-pin plate measured 200 times with fresh 2 um noise (noise seeds 1000-1199), each calibrated.
# The spread of `parameter_error` over the draws against the mean reported `std_error` checks the
# standard errors (benchmarks/study_demo.py prints the ratios; they should be within 15 % of 1).
#
#   mechcal study examples/studies/monte_carlo.yaml
description: Trijoint 900H, one machine, 200 noise draws (Monte Carlo of the standard errors)

pipeline: trijoint_pipeline.yaml

simulate:
  targets: pin_plate
  noise: 2um
  machine_seed: 42

axes:
  simulate.seed: {range: [1000, 1200]}

metrics: [parameter_error, std_error, parameter_error_over_sigma, sigma_hat, verdict, run_time]

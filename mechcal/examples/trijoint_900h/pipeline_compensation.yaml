# The Trijoint 900H with errors its model lacks (guide bow 8 um, waviness 1.5 um at 200 mm, a drive
# error of 1 um at 25 mm pitch: unmodelled_calibration.truth.yaml), calibrated and then compensated
# (docs/compensation.md): the method (residual map or extended model) chosen by cross-validation.
#
#   mechcal run examples/trijoint_900h/pipeline_compensation.yaml
mechanism: {name: trijoint_900h}
data:
  calibration: unmodelled_calibration.csv
  validation: unmodelled_validation.csv     # reported, never used for a choice
weights:
  sigma: {xV: 0.002, yV: 0.002}
compensation:
  method: auto
  folds: 5
  extended: {drive_pitch: 25.0}
output:
  directory: results_compensation

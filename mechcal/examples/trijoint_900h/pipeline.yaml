# Calibrate a simulated Trijoint 900H from its 99-pin plate.
# Made with (from this folder):
#   mechcal simulate -m trijoint_900h --targets pin_plate --noise 2um --machine-seed 7 --seed 1 -o calibration.csv
#   mechcal simulate -m trijoint_900h --targets grid --nx 21 --ny 17 --x -540 540 --y -440 440 \
#                    --noise 2um --machine-seed 7 --seed 2 -o validation.csv
# The *.truth.yaml files beside the data hold the true machine, to score the result.
# Run:  mechcal run pipeline.yaml      (or, from anywhere: mechcal run --example trijoint_900h)

mechanism:
  name: trijoint_900h          # built-in design (mm, rad); `design: FILE` to use another

data:
  calibration: calibration.csv # the files declare their units (# units: length=mm, angle=rad)
  validation: validation.csv   # 357 held-out poses on a 21 x 17 grid

parameters:
  free: all                    # all 10 dimensions (docs/mechanisms.md, Trijoint 900H)

weights:
  sigma: {xV: 0.002, yV: 0.002}   # probing noise, 1 sigma, in the data's length unit (mm)

solver:
  max_iterations: 20
  ftol: 1.0e-10
  xtol: 1.0e-10
  scaling: columns             # SVD of J with unit-norm columns

output:
  directory: results           # relative to this file

report:
  correlation_threshold: 0.9

# A UR10-like arm (serial_mdh's packaged design) calibrated from its tool positions.  The data are
# simulated first, from the repository root (docs/commands.md):
#
#   mechcal simulate -m serial_mdh --targets random --count 60 --noise 5um --machine-seed 4 \
#       --seed 5 -o examples/serial_ur10/calibration.csv
#   mechcal run examples/serial_ur10/pipeline.yaml
#
# An arm has exact redundancies (parallel axes, base and link 1, tool and link 6): 'identifiable'
# calibrates a maximal identifiable subset and says which parameters it fixed and why.
mechanism: {name: serial_mdh}
data:
  calibration: calibration.csv
parameters: {free: identifiable}
weights:
  sigma: {x: 0.005, y: 0.005, z: 0.005}
output:
  directory: results

# Calibrate a six-axis arm described by its URDF (arm6.urdf, axes 2, 3 and 4 parallel), measured at
# three targets on its flange by a tracker (10 µm, 1 sigma).  The parameters are corrections of the
# URDF's own joints: J_x, J_y, J_z, J_rx, J_ry, J_rz and J_offset per joint, the base frame and the
# three targets' positions on tool0 (docs/urdf.md).
# Made with (from this folder):
#   mechcal simulate -m urdf --design arm6.urdf --option base=base_link --option tip=tool0 \
#     --option markers=3 --option "marker_points=[[0.06,0,0.03],[-0.03,0.05,0.03],[-0.03,-0.05,0.05]]" \
#     --targets random --n 60 --noise 10um --machine-seed 5 --seed 1 -o calibration.csv
#   (the same with --n 100 --seed 2 -o validation.csv)
# The *.truth.yaml files beside the data hold the true machine.
# Run:  mechcal run pipeline.yaml;  then  mechcal export results -f urdf -o arm6_calibrated.urdf

mechanism:
  name: urdf
  design: arm6.urdf
  options:
    base: base_link            # the chain runs from this link ...
    tip: tool0                 # ... to this one (fixed joints folded in)
    markers: 3                 # outputs x1 y1 z1 x2 y2 z2 x3 y3 z3 (m)
    # where the targets sit on tool0, roughly (from the drawing of the target holder)
    marker_points: [[0.06, 0.0, 0.03], [-0.03, 0.05, 0.03], [-0.03, -0.05, 0.05]]

data:
  calibration: calibration.csv # the files declare their units (# units: length=m, angle=rad)
  validation: validation.csv   # 100 held-out poses

parameters:
  free: identifiable           # a URDF's corrections are redundant: keep an identifiable subset

weights:
  sigma: {x1: 1.0e-5, y1: 1.0e-5, z1: 1.0e-5, x2: 1.0e-5, y2: 1.0e-5, z2: 1.0e-5,
          x3: 1.0e-5, y3: 1.0e-5, z3: 1.0e-5}

output:
  directory: results           # relative to this file

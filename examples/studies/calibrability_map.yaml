# Calibrability map of the Trijoint 900H over its two arm lengths: C = cond(J^T J) and the
# observability indices O1-O5 of the 99-pin plate at each design (l3 x l4: 20 x 20 = 400 designs),
# and the positioning uncertainty the plate predicts over a 30 x 30 grid with 2 um probing noise.
# No machine is simulated and nothing is fitted: these metrics need only the design and the poses.
#
#   mechcal study examples/studies/calibrability_map.yaml      # -> calibrability_map.nc
description: Trijoint 900H, pin plate, calibrability and observability over l3 x l4

pipeline: trijoint_pipeline.yaml      # free: all, sigma 2 um

simulate:
  targets: pin_plate                  # the design's 11 x 9 plate (its targets stay the same)
  validation: {targets: grid, nx: 30, ny: 30}

axes:
  design.nominal.l3: {linspace: [1150, 1350, 20]}     # mm (nominal 1200)
  design.nominal.l4: {linspace: [600, 800, 20]}       # mm (nominal 700)

metrics: [calibrability, calibrability_scaled, rank, O1, O2, O3, O4, O5, O1_si, O3_si,
          predicted_validation_rms, predicted_validation_max, run_time]

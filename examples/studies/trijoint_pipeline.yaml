# The base pipeline of the Trijoint 900H studies in this folder.  A study simulates each case's
# data (its `simulate:` block), so this pipeline has no `data:` block; run alone it is not complete.
mechanism:
  name: trijoint_900h

parameters:
  free: all

weights:
  sigma: {xV: 0.002, yV: 0.002}   # 2 um probing noise, 1 sigma, in the data's unit (mm)

solver:
  max_iterations: 20

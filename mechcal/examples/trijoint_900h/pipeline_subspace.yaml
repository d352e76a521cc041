# The modified calibration (weak-subspace stage) on a simulated Trijoint 900H whose
# guides are not straight and whose drives have a periodic error: errors the model lacks.
# Three data sets, three roles:
#   unmodelled_calibration.csv  99-pin plate, 2 um noise     -> fitted
#   unmodelled_lines.csv        3 + 3 straight lines, 0.5 um -> choose the variant (straightness)
#   unmodelled_validation.csv   21 x 17 grid, 2 um noise     -> reported only
# Made with (from this folder), U="--guide-bow 8um --guide-wave 1.5um --guide-wave-pitch 200mm
#                                  --drive-error 1um --drive-pitch 25mm":
#   mechcal simulate -m trijoint_900h --targets pin_plate --noise 2um --machine-seed 11 --seed 1 $U -o unmodelled_calibration.csv
#   mechcal simulate -m trijoint_900h --targets lines --lines-h 3 --lines-v 3 --line-points 40 \
#                    --noise 0.5um --machine-seed 11 --seed 2 $U -o unmodelled_lines.csv
#   mechcal simulate -m trijoint_900h --targets grid --nx 21 --ny 17 --x -540 540 --y -440 440 \
#                    --noise 2um --machine-seed 11 --seed 3 $U -o unmodelled_validation.csv
# Run:  mechcal run pipeline_subspace.yaml
# Change `weighted_sum_ga` to `nsga2` for the whole Pareto set.

mechanism:
  name: trijoint_900h

data:
  calibration: unmodelled_calibration.csv
  selection: unmodelled_lines.csv
  validation: unmodelled_validation.csv

weights:
  sigma: {xV: 0.002, yV: 0.002}

subspace:
  iterations: 3            # m_it, as in the paper
  free_directions: 2       # k: 6 variables in all
  freed: all
  bound_factor: 3.0        # +- 3 sigma / sqrt(s_k)
  objectives:
    - {name: mean_abs, weight: 1.0}
    - {name: max_abs, weight: 1.0}
  optimizer: {name: weighted_sum_ga, population: 40, evaluations: 2000, seed: 1}
  select: selection:straightness   # choose on the lines; straightness is reported, not fitted

output:
  directory: results_subspace

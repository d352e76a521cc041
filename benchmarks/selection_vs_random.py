"""Does pose selection matter?  20 chosen poses vs 20 random ones, on simulated Trijoint 900H machines.

From 2,000 random candidate targets over the pin plate's rectangle, 20 poses
are chosen once at the nominal design (``d_optimal``, and ``task`` for the
30 x 30 grid below); every machine also gets its own 20 random candidates.
For each of ``--machines`` simulated machines (``mechcal.simulate``,
``machine_seed`` k: manufacturing errors of the design's ranges, 2 µm probing
noise) each set is measured, calibrated (``mechcal.calibrate`` with the
probing sigma) and scored on held-out positions: a 30 x 30 grid over the
plate, where the calibrated controller commands the inputs
``S = inverse(d_hat, target)`` and the true machine goes to
``forward(d_true, S)``; the positioning error is that position minus the
target (its length, RMS over the grid, in µm).  The 99-pin plate is the
reference.

Beside the mean realised RMS the table gives the predicted RMS uncertainty of
each set (``mechcal.core.observability``: ``(JᵀJ)⁻¹`` for the stated sigma,
propagated to the grid) and the root-mean-square of the realised RMS over the
machines, which it predicts (a Monte Carlo check of the prediction).

Run from the repository root::

    PYTHONPATH=. python benchmarks/selection_vs_random.py [--machines 40] [--count 20]
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from _common import git_state  # noqa: E402

import mechcal  # noqa: E402
from mechcal.core.observability import candidate_scale, candidates_from_targets, observability  # noqa: E402
from mechcal.core.selection import select  # noqa: E402
from mechcal.simulation import grid, pin_plate, random_targets  # noqa: E402

NOISE = 0.002            # mm, 1 sigma per axis
SIGMA = {"xV": NOISE, "yV": NOISE}


def held_out_rms(mech, d_hat, d_true, targets):
    """RMS length (mm) of the true position minus the target when ``d_hat`` commands the inputs."""
    S = mech.inverse(d_hat, targets)
    err = mech.forward(d_true, S) - targets
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--machines", type=int, default=40, help="simulated machines (>= 20; default 40)")
    ap.add_argument("--candidates", type=int, default=2000)
    ap.add_argument("--count", type=int, default=20, help="poses per calibration (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the candidates and the random sets")
    args = ap.parse_args(argv)
    if args.machines < 20:
        ap.error("--machines must be >= 20")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    print(f"mechcal {git_state(root)}")

    mech = mechcal.load_mechanism("trijoint_900h")
    plate = mech.design.extras["pin_plate"]
    rng = np.random.default_rng(args.seed)
    cands = candidates_from_targets(mech, random_targets(mech, args.candidates, plate["x"], plate["y"], rng))
    task = candidates_from_targets(mech, grid(mech, (30, 30), plate["x"], plate["y"]))
    chosen = {name: select(mech, cands, args.count, name, sigma=SIGMA, task=task).indices
              for name in ("d_optimal", "task")}
    D = candidate_scale(mech, cands, sigma=SIGMA)

    def predicted(data):
        obs = observability(mech, data, sigma=SIGMA, task=task, scale=D)
        return obs.task.rms, obs.scaled.o1

    sets = {"d_optimal": lambda k: cands.V[chosen["d_optimal"]],
            "task": lambda k: cands.V[chosen["task"]],
            "random": lambda k: cands.V[np.random.default_rng([args.seed, k]).choice(
                args.candidates, args.count, replace=False)],
            "99-pin plate": lambda k: pin_plate(mech)}
    rms = {name: [] for name in sets}
    pred = {name: [] for name in sets}
    failed = {name: 0 for name in sets}
    for k in range(args.machines):
        for name, targets_of in sets.items():
            targets = targets_of(k)
            sim = mechcal.simulate(mech, targets, noise=NOISE, machine_seed=1000 + k, seed=2000 + k)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = mechcal.calibrate(mech, sim.data, sigma=SIGMA)
            if not r.success:
                failed[name] += 1
            rms[name].append(held_out_rms(mech, r.d, sim.d_true, task.V))
            if name == "random" or k == 0:
                pred[name].append(predicted(candidates_from_targets(mech, targets))[0])
    rms = {name: np.array(v) * 1000 for name, v in rms.items()}      # µm
    print(f"Trijoint 900H, {args.machines} machines, {args.count} poses from {args.candidates} random "
          f"candidates (2 µm noise); held-out error on a 30 x 30 grid over the plate, µm:")
    print(f"{'poses':16}{'mean RMS':>10}{'median':>9}{'worst':>9}{'RMS of RMS':>12}{'predicted':>11}"
          f"{'not converged':>15}")
    for name in sets:
        v = rms[name]
        print(f"{name:16}{v.mean():>10.3f}{np.median(v):>9.3f}{v.max():>9.3f}{np.sqrt(np.mean(v**2)):>12.3f}"
              f"{np.sqrt(np.mean(np.square(pred[name]))) * 1000:>11.3f}{failed[name]:>15}")
    better = int(np.sum(rms["d_optimal"] < rms["random"]))
    better_task = int(np.sum(rms["task"] < rms["random"]))
    print("(predicted: the RMS over the grid of the 1-sigma positioning uncertainty from (JᵀJ)⁻¹; for "
          "random sets the root-mean-square over the machines' sets)")
    print(f"HEADLINE: mean held-out RMS {rms['d_optimal'].mean():.3f} µm with {args.count} D-optimal poses "
          f"vs {rms['random'].mean():.3f} µm with {args.count} random ones; D-optimal better on {better} of "
          f"{args.machines} machines (task criterion: {rms['task'].mean():.3f} µm, better on {better_task})")


if __name__ == "__main__":
    main()

"""The foundation's accuracy figures, printed: parameters against the truth, Monte Carlo
standard errors, positioning of the calibrated machine, Jacobians against finite differences.

    python benchmarks/accuracy.py [--seeds 5] [--draws 200]

(The test suite asserts the same properties: tests/test_accuracy.py, tests/test_jacobians.py.)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mechcal  # noqa: E402
from mechcal.simulation import grid, pin_plate  # noqa: E402
from mechcal.testing import jacobian_errors  # noqa: E402

NOISE = 0.002   # mm: 2 um probing noise


def positioning_rms(mech, d_cal, d_true, n=50):
    """Command the calibrated model to a dense grid inside the plate; see where the true machine goes."""
    targets = grid(mech, (n, n), (-544.5, 544.5), (-445.5, 445.5))     # the plate shrunk by 1 %
    reached = mech.forward(d_true, mech.inverse(d_cal, targets))
    err = reached - targets
    return float(np.sqrt(np.mean(err**2))), float(np.abs(err).max())




def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--draws", type=int, default=200)
    args = ap.parse_args(argv)
    mech = mechcal.load_mechanism("trijoint_900h")
    plate = pin_plate(mech)
    sigma = {"xV": NOISE, "yV": NOISE}
    print(f"Trijoint 900H, 99 pins, {NOISE * 1000:g} um noise")
    print(f"{'machine seed':>12} {'max |d - d_true|/SE':>20} {'positioning RMS [um]':>21} "
          f"{'max [um]':>9} {'residual RMS [um]':>18}")
    for seed in range(1, args.seeds + 1):
        sim = mechcal.simulate(mech, plate, noise=NOISE, machine_seed=seed, seed=100 + seed)
        r = mechcal.calibrate(mech, sim.data, sigma=sigma)
        z = np.abs(r.d - sim.d_true) / r.std_error
        rms, mx = positioning_rms(mech, r.d, sim.d_true)
        print(f"{seed:>12} {z.max():>20.2f} {rms * 1000:>21.3f} {mx * 1000:>9.3f} "
              f"{r.residual_rms[-1] * 1000:>18.3f}")

    truth = mechcal.simulate(mech, plate, noise=0.0, machine_seed=42, seed=0)
    ds, ses = [], []
    for k in range(args.draws):
        sim = mechcal.simulate(mech, plate, noise=NOISE, d_true=truth.d_true, seed=1000 + k)
        r = mechcal.calibrate(mech, sim.data, sigma=sigma)
        ds.append(r.d)
        ses.append(r.std_error)
    spread = np.std(ds, axis=0, ddof=1)
    reported = np.mean(ses, axis=0)
    print(f"\nMonte Carlo, {args.draws} noise draws on one machine: empirical std / reported std error")
    print("  " + "  ".join(f"{n}={v:.3f}" for n, v in zip(mech.parameter_names, spread / reported)))
    print(f"  worst |ratio - 1| = {np.abs(spread / reported - 1).max():.3f} (limit 0.15)")

    S = mech.inverse(mech.nominal, plate)
    rng = np.random.default_rng(0)
    kinds = np.array(mech.parameter_kinds)
    perturbed = mech.nominal + np.where(kinds == "length", 0.5, 3e-4) * rng.choice((-1, 1), 10)
    for label, d in (("nominal", mech.nominal), ("perturbed", perturbed)):
        errs = jacobian_errors(mech, d, S, plate)
        print(f"\nJacobians vs Richardson central differences at the {label} design (max relative "
              f"error per column, limit 1e-7): " + ", ".join(f"{k} {v:.1e}" for k, v in errs.items()))


if __name__ == "__main__":
    main()

"""Benchmark: how fast a calibration could be -- a bare Gauss-Newton on mechcal's own evaluator.

The 0.5x-scipy targets of ``bench_calibrate.py`` and ``bench_serial.py`` ask
``mechcal.calibrate`` (checks, start, solve, covariance, verdict, result) to
take half of what scipy's Levenberg-Marquardt takes on an independent model.
This measures the floor under that: the same number of linearisations as
``mechcal.calibrate`` made, from the start it chose, over the free set it
chose, each the QR of ``[J | f]`` and the column-scaled SVD of ``R`` that the
solver uses, and the step -- nothing else (no data checks, no step control,
no rank decision, no covariance, no verdict, no result).  It reaches
mechcal's ``d`` (printed: the largest relative difference), so it is the
same solve.  All times are minima over batches in one process, repetitions
interleaved:

* ``bare Gauss-Newton``: the floor just described;
* ``mechcal.calibrate``: as the target benchmark calls it;
* ``scipy-indep``: ``least_squares(method='lm')`` on the hand-written numpy model
  (``benchmarks/scipy_harness.py``, the targets' baseline, checked against
  mechcal's model).

Beside them, one evaluation of ``f`` and ``df/dd`` on every pose and one SVD of
the free set's size: what each linearisation costs at least.

Run from the repository root (``MECHCAL_EVALUATOR=compiled`` for the compiled evaluator)::

    python benchmarks/bench_floor.py                 # the Trijoint's 99 pins
    python benchmarks/bench_floor.py --arm /tmp/ur10 # the folder of ur10_convert.py
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from _common import git_state  # noqa: E402
from scipy_harness import Residuals, check_model, independent_model, least_squares_run  # noqa: E402

import mechcal  # noqa: E402
from mechcal.simulation import pin_plate  # noqa: E402


def bare_gauss_newton(mech, data, d_start, free, linearisations):
    """``linearisations`` evaluations of ``f, df/dd`` from ``d_start`` over the ``free`` mask, each
    followed by mechcal's step (QR of ``[J | f]``, SVD of the column-scaled ``R``), the last one not."""
    d = np.array(d_start, float)
    idx = np.flatnonzero(free)
    for it in range(linearisations):
        f, J = mech.f_and_df_dd(d, data.S, data.V)
        A = J.reshape(f.size, -1)[:, idx]
        R = np.linalg.qr(np.column_stack([A, f.ravel()]), mode="r")
        Rj, qtf = R[:-1, :-1], R[:-1, -1]
        scale = 1.0 / np.sqrt((Rj * Rj).sum(axis=0))
        U, s, Vt = np.linalg.svd(Rj * scale)
        if it < linearisations - 1:
            d[idx] -= scale * (Vt.T @ ((U.T @ qtf) / s))
    return d


def best_of(fns: dict, batches: int, number: int) -> dict:
    """Per-call minimum over ``batches`` batches of ``number`` calls, the functions interleaved."""
    for fn in fns.values():
        for _ in range(3):
            fn()
    best = {k: np.inf for k in fns}
    for _ in range(batches):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            best[k] = min(best[k], (time.perf_counter() - t0) / number)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm", type=Path, help="output folder of ur10_convert.py (default: the Trijoint)")
    ap.add_argument("--batches", type=int, default=7, help="batches per method (default 7)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")           # the fits' warnings are not what is measured
    if args.arm is None:
        mech = mechcal.load_mechanism("trijoint_900h")
        data = mechcal.simulate(mech, pin_plate(mech), noise=0.002, machine_seed=1, seed=2).data
        kwargs, label, number = dict(ftol=1e-10, xtol=1e-10), "Trijoint 900H, 99 pins", 100
    else:
        from mechcal.mechanisms.serial_mdh import SerialMDH

        mech = SerialMDH.from_design(args.arm / "design.yaml")
        data = mechcal.read_measurements(args.arm / "calibration.csv", mech)
        kwargs, label, number = dict(free="identifiable"), f"6-axis arm, {args.arm}", 30

    def calibrate():
        return mechcal.calibrate(mech, data, **kwargs)

    result = calibrate()
    free = np.asarray(result.free, bool)
    model = independent_model(mech)
    check_model(model, mech, mech.nominal, data.S, data.V, label=label)
    scipy_res = Residuals(mech, data, free, None, mech.nominal, model=model)
    tol = dict(ftol=1e-10, xtol=1e-10, gtol=1e-10)

    def bare():
        return bare_gauss_newton(mech, data, result.d_start, free, result.nfev)

    def scipy_indep():
        return least_squares_run(scipy_res.f_and_jac, scipy_res.x0, method="lm", max_nfev=None, **tol)

    reached = float(np.max(np.abs(bare() - result.d) / np.maximum(np.abs(result.d), 1e-9)))
    k = int(free.sum())
    R = np.triu(np.random.default_rng(0).normal(size=(k, k)))
    parts = best_of({"f and df/dd, every pose": lambda: mech.f_and_df_dd(result.d, data.S, data.V),
                     f"SVD {k} x {k}": lambda: np.linalg.svd(R)}, args.batches, 10 * number)
    times = best_of({"bare Gauss-Newton": bare, "mechcal.calibrate": calibrate, "scipy-indep": scipy_indep},
                    args.batches, number)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    evaluator = os.environ.get("MECHCAL_EVALUATOR", "numpy")
    print(f"bench_floor: {label}; {data.n} poses, {k} free parameters, {result.nfev} linearisations "
          f"from mechcal's start ({result.start.initial}); evaluator {evaluator}; "
          f"mechcal at {git_state(root)}")
    print(f"  bare Gauss-Newton reaches mechcal's d to {reached:.1e} (largest relative difference)")
    for name, t in parts.items():
        print(f"  {name:<28} {t * 1e3:8.4f} ms")
    for name, t in times.items():
        print(f"  {name:<28} {t * 1e3:8.4f} ms   {t / times['scipy-indep']:5.2f}x scipy-indep")
    print(f"HEADLINE: floor (bare Gauss-Newton) {times['bare Gauss-Newton'] / times['scipy-indep']:.2f}x "
          f"scipy-indep, mechcal.calibrate {times['mechcal.calibrate'] / times['scipy-indep']:.2f}x "
          f"({evaluator} evaluator; the targets are 0.5x)")


if __name__ == "__main__":
    main()

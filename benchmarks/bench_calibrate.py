"""Benchmark: the 99-pin Trijoint 900H calibration, mechcal vs scipy's Levenberg-Marquardt.

Both solvers start from the nominal design and run to convergence on the same
residuals (``f`` of ``Mechanism.f_and_df_dd``, flattened) and the same analytic
Jacobian (``df/dd`` reshaped to ``(2n, 10)``).  Repetitions of all methods are
interleaved (rotating order) so that machine noise hits them alike; the
headline is the ratio of the medians, mechcal / scipy.

scipy is run in three ways (all through ``benchmarks/scipy_harness.py``):

* ``scipy-shared``: ``fun`` calls ``f_and_df_dd`` once and keeps ``df/dd`` for
  ``jac`` at the same ``x`` (the same one-call evaluation mechcal uses);
* ``scipy-split``: ``fun`` calls ``Mechanism.f`` and ``jac`` calls ``f_and_df_dd``;
* ``scipy-indep``: as ``scipy-shared`` on the hand-written numpy model of the
  machine (``benchmarks/independent_models.py``), checked against mechcal's
  ``f_and_df_dd`` to 1e-10 and timed beside it in the same run.

The faster of the first two is the baseline of the headline ratio; a second
headline line gives the ratio to ``scipy-indep``.

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_calibrate.py [--repeat 30] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import io
import os
import pstats
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from _common import blas_threads, git_state  # noqa: E402
from scipy_harness import Residuals, check_model, independent_model, least_squares_run  # noqa: E402

import mechcal  # noqa: E402
from mechcal.simulation import pin_plate  # noqa: E402


def make_scipy_solvers(mech, data, tol, report_cost=False):
    """The scipy variants as zero-argument callables returning a :class:`scipy_harness.ScipyRun`."""
    plain = Residuals(mech, data)                              # mechcal's model, unit weights
    independent = Residuals(mech, data, model=independent_model(mech))
    opts = dict(method="lm", max_nfev=None, report_cost=report_cost, **tol)

    def shared():
        return least_squares_run(plain.f_and_jac, plain.x0, **opts)

    def split():
        return least_squares_run(None, plain.x0, fun=plain.residuals, jac=lambda x: plain.f_and_jac(x)[1],
                                 **opts)

    def hand_written():
        return least_squares_run(independent.f_and_jac, independent.x0, **opts)

    return {"scipy-shared": shared, "scipy-split": split, "scipy-indep": hand_written}


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def percall(fn, number):
    """Median per-call time of ``fn`` over 5 batches of ``number`` calls."""
    batches = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        batches.append((time.perf_counter() - t0) / number)
    return float(np.median(batches))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=30, help="timed repetitions per method (>= 20; default 30)")
    ap.add_argument("--warmup", type=int, default=3, help="untimed repetitions per method first (default 3)")
    ap.add_argument("--noise", type=float, default=0.002, help="probing noise, mm (default 0.002 = 2 um)")
    ap.add_argument("--machine-seed", type=int, default=1)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--ftol", type=float, default=1e-10, help="ftol of both solvers (mechcal default 1e-10)")
    ap.add_argument("--xtol", type=float, default=1e-10, help="xtol of both solvers (mechcal default 1e-10)")
    ap.add_argument("--gtol", type=float, default=1e-10, help="gtol of scipy (mechcal has none)")
    ap.add_argument("--profile", action="store_true",
                    help="also cProfile 200 calls of mechcal.calibrate and print where the time goes")
    args = ap.parse_args(argv)
    if args.repeat < 20:
        ap.error("--repeat must be >= 20")

    mech = mechcal.load_mechanism("trijoint_900h")
    sim = mechcal.simulate(mech, pin_plate(mech), noise=args.noise,
                           machine_seed=args.machine_seed, seed=args.seed)
    S, V = sim.data.S, sim.data.V
    n = sim.data.n
    tol = {"ftol": args.ftol, "xtol": args.xtol, "gtol": args.gtol}

    methods = {"mechcal": lambda: mechcal.calibrate(mech, sim.data, ftol=args.ftol, xtol=args.xtol)}
    methods.update(make_scipy_solvers(mech, sim.data, tol))
    names = list(methods)

    # --- correctness: same solution? (and the hand-written model against mechcal's)
    model_lines = []
    check = check_model(independent_model(mech), mech, mech.nominal, S, V, out=model_lines.append,
                        label="trijoint_900h pin plate, at the nominal (the start of the fit)")
    r = methods["mechcal"]()
    se = r.std_error
    sols = {"mechcal": (r.d, float(r.residual_rms[-1]), r.nfev, "-", r.success, r.message)}
    for name, run in make_scipy_solvers(mech, sim.data, tol, report_cost=True).items():
        res = run()
        rms = float(np.sqrt(res.cost / (2 * n)))              # cost: |r|² over the 2n residuals
        sols[name] = (res.x, rms, res.nfev, res.njev, res.success, res.message)

    # --- timing, interleaved, rotating order
    for _ in range(args.warmup):
        for name in names:
            methods[name]()
    times = {name: [] for name in names}
    gc.collect()
    gc.disable()            # as timeit does: no collector pauses inside a timed call
    try:
        for rep in range(args.repeat):
            k = rep % len(names)
            for name in names[k:] + names[:k]:
                dt, _ = timed(methods[name])
                times[name].append(dt)
    finally:
        gc.enable()
    t = {name: np.array(v) for name, v in times.items()}
    med = {name: float(np.median(v)) for name, v in t.items()}

    # --- evaluation cost per call (the floor: nfev evaluations)
    t_fdd = percall(lambda: mech.f_and_df_dd(r.d, S, V), 200)
    t_f = percall(lambda: mech.f(r.d, S, V), 200)

    print(f"bench_calibrate: trijoint_900h, {n} pin-plate poses, noise {args.noise * 1e3:g} um, "
          f"machine_seed {args.machine_seed}, seed {args.seed}")
    scipy_version = __import__("scipy").__version__
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, scipy {scipy_version}, "
          f"repeat {args.repeat} (interleaved, rotating order), warmup {args.warmup}")
    pkg = os.path.dirname(os.path.abspath(mechcal.__file__))
    print(f"mechcal from {pkg} at {git_state(os.path.dirname(pkg))}")
    print(f"cpus {os.cpu_count()}, BLAS threads: {blas_threads()}")
    print(f"tolerances: ftol {args.ftol:g}, xtol {args.xtol:g} (both); gtol {args.gtol:g} (scipy); "
          f"scipy method='lm', x_scale='jac'")
    print("scipy variants (benchmarks/scipy_harness.py): shared = one f_and_df_dd call for fun and jac; "
          "split = m.f, then f_and_df_dd; indep = the hand-written model (independent_models.py), shared")
    for line in model_lines:
        print(line)
    print()
    print("Solutions (starting from m.nominal)")
    hdr = f"  {'method':<14}{'success':>8}{'nfev':>6}{'njev':>6}{'final RMS [um]':>16}" \
          f"{'max|d-d_mechcal|/SE':>21}{'max|d-d_true|/SE':>18}"
    print(hdr)
    for name in names:
        d, rms, nfev, njev, ok, _ = sols[name]
        dev = np.max(np.abs(d - r.d) / se)
        true = np.max(np.abs(d - sim.d_true) / se)
        print(f"  {name:<14}{str(bool(ok)):>8}{nfev:>6}{njev:>6}{rms * 1e3:>16.6f}{dev:>21.3e}{true:>18.3f}")
    print("  (mechcal nfev = linearisations, each one f_and_df_dd on all poses; "
          f"mechcal: {r.n_iterations} iterations, {r.message})")
    for name in names[1:]:
        print(f"  ({name}: {sols[name][5]})")
    print()
    print(f"Time per calibration [ms] over {args.repeat} repetitions")
    print(f"  {'method':<14}{'median':>9}{'min':>9}{'p25':>9}{'p75':>9}"
          f"{'mechcal/this':>14}{'paired':>9}{'of mins':>9}")
    for name in names:
        v = t[name] * 1e3
        ratio = med["mechcal"] / med[name]
        paired = float(np.median(t["mechcal"] / t[name]))
        of_mins = float(t["mechcal"].min() / t[name].min())
        print(f"  {name:<14}{np.median(v):>9.3f}{v.min():>9.3f}{np.percentile(v, 25):>9.3f}"
              f"{np.percentile(v, 75):>9.3f}{ratio:>14.3f}{paired:>9.3f}{of_mins:>9.3f}")
    print("  (mechcal/this = ratio of medians; paired = median of the per-repetition ratios; "
          "of mins = ratio of the minima)")
    spread = max((np.percentile(v, 75) - np.percentile(v, 25)) / np.median(v) for v in t.values())
    if spread > 0.25:
        print(f"  WARNING: noisy run (largest interquartile range = {100 * spread:.0f}% of the median); "
              f"trust the paired ratio and the ratio of minima more, or rerun")
    print()
    print("Evaluation cost at the solution (median of 5 batches of 200 calls)")
    print(f"  m.f_and_df_dd (99 poses): {t_fdd * 1e3:.4f} ms   m.f: {t_f * 1e3:.4f} ms")
    floor = r.nfev * t_fdd
    print(f"  mechcal: {r.nfev} x f_and_df_dd = {floor * 1e3:.3f} ms of {med['mechcal'] * 1e3:.3f} ms "
          f"({100 * floor / med['mechcal']:.0f}% evaluation, the rest solver + result assembly)")
    best = min(("scipy-shared", "scipy-split"), key=lambda k: med[k])
    ratio = med["mechcal"] / med[best]
    verdict = ("meets the aim" if ratio <= 0.5
               else "meets the target" if ratio <= 1.0 else "MISSES the target")
    ratio_ind = med["mechcal"] / med["scipy-indep"]
    mismatch = "" if check.ok else "; VALUES MISMATCH"
    print(f"  independent model: {check.t_model * 1e3:.4f} ms per call vs m.f_and_df_dd "
          f"{check.t_mechcal * 1e3:.4f} ms (ratio {check.ratio:.2f}{mismatch})")
    print()
    print(f"HEADLINE: mechcal / scipy (fastest variant, {best}) = {ratio:.3f}  "
          f"(target <= 1.0, aim 0.5): {verdict}")
    print(f"HEADLINE (independent baseline): mechcal / scipy-indep (scipy on the hand-written model) = "
          f"{ratio_ind:.3f}  (target <= 0.5): {'meets' if ratio_ind <= 0.5 else 'MISSES'} the target")

    if args.profile:
        print()
        print("cProfile of 200 x mechcal.calibrate (sorted by total time per function, top 25)")
        pr = cProfile.Profile()
        pr.enable()
        for _ in range(200):
            methods["mechcal"]()
        pr.disable()
        buf = io.StringIO()
        st = pstats.Stats(pr, stream=buf)
        st.sort_stats("tottime").print_stats(25)
        st.sort_stats("cumulative").print_stats(25)
        print(buf.getvalue())


if __name__ == "__main__":
    main()

"""Benchmark: 1,000 noise draws of the 99-pin Trijoint calibration, batched vs 1,000 calibrate calls.

The example ``examples/trijoint_900h`` (mechanism ``trijoint_900h``, data
``calibration.csv``, the pipeline's sigma of 0.002 mm on ``xV``, ``yV``) is
calibrated ``--draws`` times with fresh noise (seed ``--seed``):

* ``monte_carlo``: :func:`mechcal.results.montecarlo.monte_carlo`, the whole
  public call (reference calibration, the draws in one vectorised Gauss-Newton,
  the summary and the ``xarray.Dataset``);
* ``loop``: ``mechcal.calibrate`` on each of the same noisy data sets
  (``MonteCarlo.draws.measurements(k)``, made before the clock starts).

Repetitions are interleaved (monte_carlo, loop, monte_carlo, ...); the
headline is the median time of ``monte_carlo`` against the target of 0.2 s
and the ratio of the medians, loop / monte_carlo, measured in the same run.
It also checks that both give the same parameters (relative difference
<= 1e-9) and the coverage of the reported 95 % intervals (93-97 % averaged
over the parameters).  On this shared 2-CPU machine wall times depend on the
load: the load average and the process (CPU) time of ``monte_carlo`` are
printed beside them.

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_montecarlo.py [--draws 1000] [--repeat 3] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from _common import blas_threads, git_state  # noqa: E402

import mechcal  # noqa: E402
import mechcal.core.solver  # noqa: E402
from mechcal.core import montecarlo as core_mc  # noqa: E402
from mechcal.io.yamlfile import load_file  # noqa: E402
from mechcal.results.montecarlo import monte_carlo  # noqa: E402

EXAMPLE = ROOT / "examples" / "trijoint_900h"
TARGET_S = 0.2


def timed(fn):
    """``(wall seconds, process seconds, result)`` of ``fn()``."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def calibrate_all(mech, data_sets, sigma, loss="linear"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # FitWarnings of single draws (an outlying pose or so)
        return [mechcal.calibrate(mech, ds, sigma=sigma, loss=loss) for ds in data_sets]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3, help="loop repetitions (monte_carlo: twice as many)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--loss", default="linear", help="the loss of every fit (linear, huber, ...)")
    args = ap.parse_args(argv)

    sigma = load_file(EXAMPLE / "pipeline.yaml").data["weights"]["sigma"]
    mech = mechcal.load_mechanism("trijoint_900h")
    data = mechcal.read_measurements(EXAMPLE / "calibration.csv", mech)

    def run():
        return monte_carlo(mech, data, args.draws, sigma=sigma, seed=args.seed, loss=args.loss)

    # The same draws for the loop (the same seed gives the same noise).
    mc = core_mc.monte_carlo(mech, data, args.draws, sigma=sigma, seed=args.seed,
                             options=mechcal.core.solver.SolverOptions(loss=args.loss))
    data_sets = [mc.draws.measurements(k) for k in range(args.draws)]
    monte_carlo(mech, data, 20, sigma=sigma, loss=args.loss)                # warm up
    calibrate_all(mech, data_sets[:20], sigma, args.loss)

    t_mc, c_mc, t_loop = [], [], []
    ds, results = None, None
    for _ in range(args.repeat):
        for which in ("mc", "loop", "mc"):
            if which == "mc":
                w, c, ds = timed(run)
                t_mc.append(w)
                c_mc.append(c)
            else:
                w, _, results = timed(lambda: calibrate_all(mech, data_sets, sigma, args.loss))
                t_loop.append(w)
    d_loop = np.array([r.d for r in results])
    se_loop = np.array([r.std_error for r in results])
    d_mc, se_mc = ds["d"].values, ds["std_error"].values
    rel_d = np.abs(d_mc - d_loop) / np.abs(d_loop)
    in_se = np.abs(d_mc - d_loop) / se_loop
    rel_se = np.abs(se_mc - se_loop) / se_loop
    same = sum(r.n_iterations == ds["n_iterations"].values[k] and int(r.status) == ds["status"].values[k]
               and r.rank == ds["rank"].values[k] for k, r in enumerate(results))

    print(f"bench_montecarlo: trijoint_900h, {data.n} pin-plate poses ({EXAMPLE / 'calibration.csv'}), "
          f"sigma {sigma} (mm), {args.draws} draws, seed {args.seed}, loss {args.loss}")
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}; mechcal at {git_state(str(ROOT))}")
    print(f"cpus {os.cpu_count()}, BLAS threads: {blas_threads()}, load average at the end "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print()
    print("Same parameters? (monte_carlo vs the loop, every draw and parameter)")
    print(f"  max |d_mc - d_loop| / |d_loop|          {rel_d.max():.2e}   (target <= 1e-9)")
    print(f"  max |d_mc - d_loop| / std_error         {in_se.max():.2e}")
    print(f"  max relative difference of std_error    {rel_se.max():.2e}")
    print(f"  same iterations, status and rank        {same} of {args.draws} draws")
    print(f"  draws solved {int(ds.attrs['solved'])}, rank deficient {int(ds.attrs['rank_deficient_draws'])}")
    print()
    cov = ds["coverage"].values
    half = 1.96 * np.sqrt(cov * (1 - cov) / args.draws)
    print("Coverage of the reported 95 % intervals |d - d_true| <= 1.96 se (d_true: the reference solution)")
    print(f"  {'parameter':<10}{'unit':>5}{'coverage':>10}{'± (95% MC)':>12}{'spread':>12}{'mean se':>12}"
          f"{'spread/se':>11}{'bias/spread':>13}")
    for j, name in enumerate(ds["parameter"].values):
        spread, mse = float(ds["spread"][j]), float(ds["mean_std_error"][j])
        print(f"  {name:<10}{ds['unit'].values[j]:>5}{100 * cov[j]:>9.1f}%{100 * half[j]:>11.1f}%"
              f"{spread:>12.3e}{mse:>12.3e}{spread / mse:>11.3f}{float(ds['bias'][j]) / spread:>13.3f}")
    mean_cov = float(ds.attrs["coverage_mean"])
    cov_ok = 0.93 <= mean_cov <= 0.97
    print(f"  mean over the parameters: {100 * mean_cov:.1f}% "
          f"(target 93-97%: {'ok' if cov_ok else 'MISSED'})")
    print()
    med_mc, med_loop = float(np.median(t_mc)), float(np.median(t_loop))
    print(f"Time [s], interleaved: monte_carlo x {len(t_mc)}, loop x {len(t_loop)}")
    print(f"  monte_carlo ({args.draws} draws)  median {med_mc:.3f}  min {min(t_mc):.3f}  "
          f"max {max(t_mc):.3f}  (process time median {float(np.median(c_mc)):.3f})")
    print(f"  loop of {args.draws} calibrate    median {med_loop:.3f}  min {min(t_loop):.3f}  "
          f"max {max(t_loop):.3f}")
    print(f"  ratio loop / monte_carlo: {med_loop / med_mc:.1f} (of minima {min(t_loop) / min(t_mc):.1f})")
    same_ok = rel_d.max() <= 1e-9
    verdict = "meets the target" if med_mc <= TARGET_S else "MISSES the target"
    print()
    print(f"HEADLINE: loss {args.loss}: {args.draws} draws in {med_mc:.3f} s (target <= {TARGET_S} s: "
          f"{verdict}); {args.draws} calibrate calls {med_loop:.2f} s; monte_carlo / loop "
          f"{med_mc / med_loop:.3f} (target <= 0.1); "
          f"same parameters to {rel_d.max():.1e} ({'ok' if same_ok else 'MISSED'}); "
          f"coverage {100 * mean_cov:.1f}% ({'ok' if cov_ok else 'MISSED'})")


if __name__ == "__main__":
    main()

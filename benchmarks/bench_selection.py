"""Benchmark: choosing 30 of 2,000 Trijoint 900H candidate poses, beside one 99-pin calibration.

``mechcal.core.selection.select`` (greedy forward selection and exchange,
everything from the candidates' whitened Jacobian at the nominal design) is
timed for each criterion on 2,000 random targets over the pin plate's
rectangle; the baseline, measured in the same run and interleaved with it, is
one ``mechcal.calibrate`` on the simulated 99-pin plate (2 µm noise).  The
headline is the median time of the D-optimal selection (target <= 0.5 s) and
its ratio to the calibration.

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_selection.py [--repeat 15] [--candidates 2000] [--count 30]
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from _common import blas_threads, git_state  # noqa: E402

import mechcal  # noqa: E402
from mechcal.core.criteria import CRITERIA  # noqa: E402
from mechcal.core.observability import candidates_from_targets  # noqa: E402
from mechcal.core.selection import select  # noqa: E402
from mechcal.simulation import grid, pin_plate, random_targets  # noqa: E402

TARGET_S = 0.5
SIGMA = {"xV": 0.002, "yV": 0.002}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=15, help="timed repetitions of each (default 15)")
    ap.add_argument("--candidates", type=int, default=2000)
    ap.add_argument("--count", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0, help="seed of the random candidates")
    args = ap.parse_args(argv)

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    print(f"mechcal {git_state(root)}; BLAS threads: {blas_threads()}")
    mech = mechcal.load_mechanism("trijoint_900h")
    plate = mech.design.extras["pin_plate"]
    T = random_targets(mech, args.candidates, plate["x"], plate["y"], np.random.default_rng(args.seed))
    cands = candidates_from_targets(mech, T)
    task = candidates_from_targets(mech, grid(mech, (30, 30), plate["x"], plate["y"]))
    sim = mechcal.simulate(mech, pin_plate(mech), noise=0.002, machine_seed=1, seed=2)

    methods = {"calibrate (99 pins)": lambda: mechcal.calibrate(mech, sim.data, sigma=SIGMA)}
    for name in CRITERIA:
        methods[f"select {name}"] = (lambda name=name: select(mech, cands, args.count, name, sigma=SIGMA,
                                                               task=task))
    names = list(methods)
    results = {name: fn() for name, fn in methods.items()}          # warm-up, and the outcomes
    times = {name: [] for name in names}
    gc.collect()
    gc.disable()
    try:
        for rep in range(args.repeat):
            k = rep % len(names)
            for name in names[k:] + names[:k]:
                t0 = time.perf_counter()
                methods[name]()
                times[name].append(time.perf_counter() - t0)
    finally:
        gc.enable()
    med = {name: float(np.median(v)) for name, v in times.items()}
    base = med[names[0]]
    print(f"{args.count} of {args.candidates} candidates (random targets over the pin plate), "
          f"{args.repeat} interleaved repetitions, medians:")
    print(f"{'':24}{'median s':>10}{'min s':>10}{'/ calibrate':>13}  outcome")
    for name in names:
        r = results[name]
        what = (f"rms {r.residual_rms[-1] * 1000:.3g} µm, {r.nfev} linearisations" if name == names[0]
                else f"value {r.value:.4g} (greedy {r.greedy_value:.4g}), {r.swaps} swaps, {r.passes} passes")
        print(f"{name:24}{med[name]:>10.4f}{min(times[name]):>10.4f}{med[name] / base:>13.2f}  {what}")
    d_opt = med["select d_optimal"]
    print(f"HEADLINE: D-optimal {args.count} of {args.candidates} in {d_opt:.3f} s (target <= {TARGET_S} s: "
          f"{'yes' if d_opt <= TARGET_S else 'NO'}); {d_opt / base:.2f} x one 99-pin calibrate "
          f"({base:.3f} s) in the same run")


if __name__ == "__main__":
    main()

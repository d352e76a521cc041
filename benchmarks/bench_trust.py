"""Benchmark: trust figures of the fit (outliers, robust losses, rank on a real arm, identifiable cost).

1. Gross outliers: the Trijoint's 99 pins at 5 um noise with three poses off by
   0.2 mm, over ``--machines`` simulated machines: which poses the plain fit
   names, and the held-out positioning RMS (30 x 30 grid commanded through the
   calibrated model, evaluated on the true machine) of the plain fit, of each
   robust loss and of a fit without the three poses.
2. The UR10-like arm (the folder of ``benchmarks/ur10_convert.py``) with all 33
   parameters free at rcond 1e-10, 1e-8, 1e-6: rank, the null directions, the
   stop reason, the validation RMS against the noise-free truth beside the
   least-squares optimum of the identifiable subset.
3. ``free: identifiable`` against the kept names given: medians of
   ``--repeat`` interleaved runs in this one run.

    python benchmarks/ur10_convert.py ../shared/benchmarks/serial_ur10_mdh.json /tmp/ur10
    python benchmarks/bench_trust.py /tmp/ur10 [--machines 10] [--repeat 40]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import mechcal  # noqa: E402
from mechcal.simulation import grid, pin_plate  # noqa: E402

LOSSES = ("huber", "soft_l1", "cauchy", "tukey")


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def positioning_rms(mech, d_cal, d_true):
    targets = grid(mech, (30, 30), (-540, 540), (-440, 440))
    err = mech.forward(d_true, mech.inverse(d_cal, targets)) - targets
    return float(np.sqrt(np.mean(err**2)))


def outliers(machines: int):
    mech = mechcal.load_mechanism("trijoint_900h")
    sigma = {"xV": 0.005, "yV": 0.005}
    print(f"1. Three 0.2 mm gross errors among 99 poses at 5 um noise, {machines} machines; "
          f"held-out positioning RMS (um) on a 30 x 30 grid against the true machine")
    print(f"   {'machine':>7}  {'named by the plain fit':<24} {'clean':>6} {'plain':>6} "
          + " ".join(f"{k:>8}" for k in LOSSES))
    ratios = {k: [] for k in LOSSES}
    named_ok = 0
    for seed in range(1, machines + 1):
        sim = mechcal.simulate(mech, pin_plate(mech), noise=0.005, machine_seed=seed, seed=seed + 100)
        rng = np.random.default_rng(seed)
        bad = np.sort(rng.choice(99, 3, replace=False))
        V = sim.data.V.copy()
        V[bad] += 0.2 * rng.choice((-1.0, 1.0), (3, 2))
        data = replace(sim.data, V=V)
        plain = quiet(mechcal.calibrate, mech, data, sigma=sigma)
        clean = quiet(mechcal.calibrate, mech, sim.data.subset(np.setdiff1d(np.arange(99), bad)),
                      sigma=sigma)
        named = sorted(int(p) for p in data.pose[plain.outlier])
        named_ok += named == sorted(int(p) for p in data.pose[bad])
        a = {"clean": positioning_rms(mech, clean.d, sim.d_true),
             "plain": positioning_rms(mech, plain.d, sim.d_true)}
        for k in LOSSES:
            a[k] = positioning_rms(mech, quiet(mechcal.calibrate, mech, data, sigma=sigma, loss=k).d,
                                   sim.d_true)
            ratios[k].append(a[k] / a["clean"])
        mark = "" if named == sorted(bad.tolist()) else f" (true {sorted(bad.tolist())})"
        print(f"   {seed:>7}  {str(named) + mark:<24} {a['clean'] * 1e3:6.3f} {a['plain'] * 1e3:6.3f} "
              + " ".join(f"{a[k] * 1e3:8.3f}" for k in LOSSES))
    print(f"   the plain fit named exactly the three poses on {named_ok} of {machines} machines")
    for k in LOSSES:
        r = np.array(ratios[k])
        print(f"   {k:<8} robust / outlier-free accuracy: mean {r.mean():.3f}, worst {r.max():.3f}, "
              f"within 10 % on {(r <= 1.10).sum()} of {machines}")


def ur10(folder: Path, repeat: int):
    from mechcal.mechanisms.serial_mdh import SerialMDH

    mech = SerialMDH.from_design(folder / "design.yaml")
    cal = mechcal.read_measurements(folder / "calibration.csv", mech)
    val = mechcal.read_measurements(folder / "validation.csv", mech)
    truth = yaml.safe_load((folder / "truth.yaml").read_text())["d_true"]
    d_true = np.array([truth[n] for n in mech.parameter_names])
    p_true = mech.forward(d_true, val.S)

    def rms(d):
        return float(np.sqrt(np.mean(np.sum((mech.forward(d, val.S) - p_true) ** 2, axis=1))))

    ident = quiet(mechcal.calibrate, mech, cal, free="identifiable")
    print(f"\n2. UR10-like arm, all 33 parameters free ({cal.n} poses); validation RMS of the 3-D error "
          f"against the noise-free truth; the identifiable subset's fit: {rms(ident.d):.5f} mm")
    for rcond in (1e-10, 1e-8, 1e-6):
        r = quiet(mechcal.calibrate, mech, cal, free="all", rcond=rcond)
        print(f"   rcond {rcond:g}: rank {r.rank}, success {r.success} ({r.message}); validation "
              f"{rms(r.d):.5f} mm = {rms(r.d) / rms(ident.d):.6f} x the identifiable fit; largest "
              f"standard error {np.nanmax(r.std_error):.3g}")
        print(f"      rank rule: {r.history[-1].svd.rank_text}")
        print(f"      {len(r.null_space)} null directions: " + "; ".join(nd.text for nd in r.null_space))

    names = ident.identifiability.kept_names
    runs = {"kept names": lambda: mechcal.calibrate(mech, cal, free=names),
            "free: identifiable": lambda: quiet(mechcal.calibrate, mech, cal, free="identifiable")}
    times = {k: [] for k in runs}
    for fn in runs.values():
        fn()
    for i in range(repeat):
        order = list(runs) if i % 2 == 0 else list(runs)[::-1]
        for k in order:
            t = time.perf_counter()
            runs[k]()
            times[k].append(time.perf_counter() - t)
    a, b = (np.median(times[k]) for k in runs)
    print(f"\n3. free: identifiable vs the {len(names)} kept names, medians of {repeat} interleaved runs: "
          f"{b * 1e3:.3f} ms vs {a * 1e3:.3f} ms: ratio {b / a:.3f} (target <= 1.10)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ur10", type=Path, help="output folder of benchmarks/ur10_convert.py")
    ap.add_argument("--machines", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=40)
    args = ap.parse_args(argv)
    outliers(args.machines)
    ur10(args.ur10, args.repeat)


if __name__ == "__main__":
    main()

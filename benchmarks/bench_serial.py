"""Benchmark: UR10-like arm (serial_mdh), identifiability, accuracy and speed.

Uses the folder written by ``benchmarks/ur10_convert.py`` (design, calibration
and validation CSVs, truth).  In one run:

1. identifiability at the nominal design: rank, fixed parameters and why (and,
   for contrast, the numerical rank at the true design, where the nearly
   parallel axes make two redundancies only nearly exact);
2. calibration of the identifiable subset from the nominal design with
   :func:`mechcal.calibrate`;
3. accuracy: RMS over the validation poses of the 3-D distance between the
   positions the calibrated model predicts and the noise-free true positions
   (the model at the benchmark's true parameters, at the validation joint
   angles), beside the best achievable: the least-squares optimum of the same
   model (same free subset, others at nominal), found by scipy's
   ``least_squares`` started at the truth and evaluated the same way;
4. speed: :func:`mechcal.calibrate` beside ``scipy.optimize.least_squares``
   (Levenberg-Marquardt) on the same residuals and free subset, from the nominal,
   with finite differences and with the analytic Jacobian; repetitions
   interleaved, medians compared.

Run from the repository root::

    python3 benchmarks/ur10_convert.py /work/shared/benchmarks/serial_ur10_mdh.json /tmp/ur10
    python3 benchmarks/bench_serial.py /tmp/ur10 [--repeat 20]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from _common import git_state  # noqa: E402
from scipy_harness import Residuals, check_model, independent_model, least_squares_run  # noqa: E402

import mechcal  # noqa: E402
from mechcal.core.identifiability import identifiable_subset, scaled_rank  # noqa: E402
from mechcal.mechanisms.serial_mdh import SerialMDH  # noqa: E402


def load(folder: Path):
    mech = SerialMDH.from_design(folder / "design.yaml")
    cal = mechcal.read_measurements(folder / "calibration.csv", mech)
    val = mechcal.read_measurements(folder / "validation.csv", mech)
    truth = yaml.safe_load((folder / "truth.yaml").read_text())["d_true"]
    d_true = np.array([truth[n] for n in mech.parameter_names])
    return mech, cal, val, d_true


def rms3d(P, Q) -> float:
    """RMS of the 3-D distances between corresponding points."""
    e = np.asarray(P) - np.asarray(Q)
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def run_scipy(mech, data, free, d0, jac_kind, tight=False, model=None):
    """scipy's LM on the same residuals (benchmarks/scipy_harness.py); returns the solution, the
    harness's :class:`ScipyRun` and the calls made (scipy's ``nfev`` leaves out those of its finite
    differences).  ``analytic``: f and df/dd from one call, ``jac`` reuses it; ``model``: a
    hand-written model instead of mechcal's."""
    res = Residuals(mech, data, free, None, d0, model=model)
    tol = dict(xtol=1e-15, ftol=1e-15, gtol=1e-15) if tight else dict(xtol=1e-8, ftol=1e-8, gtol=1e-8)
    if jac_kind == "analytic":
        run = least_squares_run(res.f_and_jac, res.x0, method="lm", max_nfev=None, **tol)
    else:
        run = least_squares_run(None, res.x0, fun=res.residuals, jac="2-point", method="lm", max_nfev=None,
                                cost=lambda x: float(np.sum(res.residuals(x) ** 2)), **tol)
    return res.full(run.x), run, run.calls


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="output folder of ur10_convert.py")
    ap.add_argument("--repeat", type=int, default=20, help="timing repetitions per method")
    args = ap.parse_args(argv)
    mech, cal, val, d_true = load(args.folder)
    names = mech.parameter_names
    print(f"serial_mdh ({''.join(mech.joints)}, {mech.measure}): {len(names)} parameters, "
          f"{cal.n} calibration and {val.n} validation poses from {args.folder}")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    print(f"mechcal at {git_state(root)}; scipy through benchmarks/scipy_harness.py (x_scale='jac')")
    model = independent_model(mech)
    check_model(model, mech, mech.nominal, cal.S, cal.V,
                label="serial_mdh, calibration poses, at the nominal")

    # 1. identifiability ------------------------------------------------------
    t = time.perf_counter()
    rep = identifiable_subset(mech, cal)
    t_ident = time.perf_counter() - t
    print()
    print(rep.text())
    full = scaled_rank(mech, cal)
    kept = scaled_rank(mech, cal, rep.kept_names)
    print(f"  check: SVD rank of all {full.size} = {full.rank}; kept set: size {kept.size}, "
          f"rank {kept.rank}, condition {kept.condition:.3g} (identifiability took {t_ident * 1e3:.1f} ms)")
    at_truth = scaled_rank(mech, cal, d=d_true)
    rel = at_truth.singular_values / at_truth.singular_values[0]
    near = rel[rep.rank:at_truth.rank]
    print(f"  for contrast, at the true design the rank at rcond {rep.rcond:g} is {at_truth.rank}"
          + ("" if not near.size else
             f": {near.size} redundancies are only near ones there (relative singular values "
             f"{', '.join(f'{x:.2g}' for x in near)}; the nearly parallel axes 2-4), vs "
             f"{rel[rep.rank - 1]:.2g} for the weakest identifiable direction and "
             f"<= {rel[at_truth.rank]:.1g} for the exact ones: linearise at the nominal"))

    # 2. calibration ------------------------------------------------------------
    free = rep.kept
    res = mechcal.calibrate(mech, cal, free=rep.kept_names, validation=val)
    print()
    print(f"mechcal.calibrate on the {int(free.sum())} identifiable parameters: {res.message}, "
          f"{res.n_iterations} iterations, rank {res.rank}; calibration residual RMS "
          f"{np.sqrt(np.mean(res.residual**2)):.4f} mm per axis")

    # 3. accuracy ---------------------------------------------------------------
    p_true = mech.forward(d_true, val.S)
    d_best, sol_best, _ = run_scipy(mech, cal, free, np.where(free, d_true, mech.nominal), "analytic",
                                 tight=True)
    rms_nominal = rms3d(mech.forward(mech.nominal, val.S), p_true)
    rms_mechcal = rms3d(mech.forward(res.d, val.S), p_true)
    rms_best = rms3d(mech.forward(d_best, val.S), p_true)
    rms_truth_meas = rms3d(val.V, p_true)
    print()
    print("Validation: RMS of the 3-D error against the noise-free true positions (mm)")
    print(f"  {'nominal design':<44} {rms_nominal:10.5f}")
    print(f"  {'mechcal (identifiable subset)':<44} {rms_mechcal:10.5f}")
    print(f"  {'best achievable (LS optimum, started at truth)':<44} {rms_best:10.5f}")
    print(f"  {'(measured validation positions: the noise)':<44} {rms_truth_meas:10.5f}")
    ratio = rms_mechcal / rms_best
    print(f"  mechcal / best achievable = {ratio:.6f} ({(ratio - 1) * 100:+.4f} %; target within 2 %)")
    dd = np.abs(res.d - d_best)[free]
    print(f"  mechcal vs the LS optimum: max |parameter difference| {dd.max():.2g} "
          f"(cost {0.5 * np.sum(res.residual**2):.8g} vs {0.5 * sol_best.cost:.8g})")

    # 4. speed --------------------------------------------------------------------
    d0 = mech.nominal.copy()
    # scipy on the free set mechcal's `free="identifiable"` chooses (the set of step 1, checked)
    chosen = np.asarray(mechcal.calibrate(mech, cal, free="identifiable").free, bool)
    if not np.array_equal(chosen, free):
        print(f"  note: free='identifiable' chose {int(chosen.sum())} parameters, not the "
              f"{int(free.sum())} of step 1: scipy runs on mechcal's choice")
        free = chosen
    methods = {
        "mechcal.calibrate": lambda: mechcal.calibrate(mech, cal, free=rep.kept_names),
        "mechcal, free='identifiable'": lambda: mechcal.calibrate(mech, cal, free="identifiable"),
        "scipy lm, finite differences": lambda: run_scipy(mech, cal, free, d0, "2-point"),
        "scipy lm, analytic Jacobian": lambda: run_scipy(mech, cal, free, d0, "analytic"),
        "scipy lm, hand-written model": lambda: run_scipy(mech, cal, free, d0, "analytic", model=model),
    }
    times = {k: [] for k in methods}
    outputs = {}
    keys = list(methods)
    for _ in range(2):                      # warm-up
        for k in keys:
            outputs[k] = methods[k]()
    for i in range(args.repeat):
        for k in keys[i % len(keys):] + keys[:i % len(keys)]:
            t = time.perf_counter()
            outputs[k] = methods[k]()
            times[k].append(time.perf_counter() - t)
    print()
    print(f"Solve time from the nominal design, {int(free.sum())} free parameters, {cal.n} poses "
          f"(median of {args.repeat})")
    print(f"  {'method':<30} {'time ms':>9} {'evals':>7} {'val RMS mm':>11} {'vs mechcal':>11}")
    base = np.median(times["mechcal.calibrate"])
    for k in keys:
        out = outputs[k]
        if k.startswith("mechcal"):
            d_k, evals = out.d, f"{out.nfev}"
        else:
            d_k, _, calls = out
            evals = f"{calls['evals']}fJ" if "evals" in calls else f"{calls['fun']}"
        med = np.median(times[k])
        print(f"  {k:<30} {med * 1e3:9.3f} {evals:>7} {rms3d(mech.forward(d_k, val.S), p_true):11.5f} "
              f"{med / base:10.2f}x")
    print("  (evals: mechcal: linearisations, each f and df/dd on all poses; scipy: calls of the "
          "residuals (finite differences), or fJ: evaluations of f and df/dd together, jac reusing fun's)")
    ours = np.array(times["mechcal, free='identifiable'"])
    theirs = np.array(times["scipy lm, hand-written model"])
    ratio, paired = np.median(ours) / np.median(theirs), np.median(ours / theirs)
    verdict = "meets" if ratio <= 0.5 else "MISSES"
    print(f"HEADLINE: mechcal.calibrate(free='identifiable') / scipy lm on the hand-written model = "
          f"{ratio:.2f} (paired {paired:.2f}; target <= 0.5): {verdict} the target")


if __name__ == "__main__":
    main()

"""Benchmark: mechcal.calibrate on a large simulated data set (default 10^6 poses).

Every measurement runs in its own fresh subprocess, so that the peak resident
set size (``resource.getrusage(RUSAGE_SELF).ru_maxrss``, kB on Linux) is that
of one job only:

1. ``simulate``  : random_targets + mechcal.simulate (vectorised), timed; the
   data (S, V, d_true) are written to a temporary .npz file;
2. ``baseline``  : import mechcal, load the mechanism, load and hold the data
   (peak RSS of everything except the calibration);
3. ``calibrate`` : the same, then mechcal.calibrate from the nominal design to
   convergence, ``--repeat`` times (the first call sets the peak RSS); in the
   same process the evaluation floor is timed: one sweep of
   ``m.f_and_df_dd`` over all poses in chunks of ``chunk_size`` (what one
   linearisation cannot avoid), so ``time / (nfev x sweep)`` is the solver's
   overhead factor, robust to machine speed;
4. ``scipy``     : (unless ``--no-scipy``) scipy.optimize.least_squares(method='lm')
   on the full stacked residuals and analytic Jacobian (``scipy_harness.py``:
   one evaluation for ``fun`` and ``jac``), the same run's reference for time
   and memory.

Aims: calibration <= 10 s, peak RSS of the calibration process <= 500 MB.

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_large.py [--poses 1000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from _common import blas_threads, git_state

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

X_RANGE = (-550.0, 550.0)
Y_RANGE = (-450.0, 450.0)


def peak_rss_kb() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def current_rss_kb() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1


def _load(args):
    import numpy as np

    import mechcal
    from mechcal.core.data import Measurements

    mech = mechcal.load_mechanism("trijoint_900h")
    z = np.load(args.data)
    S, V, d_true = z["S"], z["V"], z["d_true"]
    data = Measurements(S, V, np.arange(S.shape[0]), mech.length_unit, mech.angle_unit,
                        "<simulated>", "")
    return mechcal, mech, data, d_true


def child_simulate(args):
    import numpy as np

    import mechcal
    from mechcal.simulation import random_targets

    mech = mechcal.load_mechanism("trijoint_900h")
    t0 = time.perf_counter()
    targets = random_targets(mech, args.poses, X_RANGE, Y_RANGE, np.random.default_rng(args.target_seed))
    t1 = time.perf_counter()
    sim = mechcal.simulate(mech, targets, noise=args.noise, machine_seed=args.machine_seed, seed=args.seed)
    t2 = time.perf_counter()
    np.savez(args.data, S=sim.data.S, V=sim.data.V, d_true=sim.d_true)
    return {"t_targets": t1 - t0, "t_simulate": t2 - t1, "peak_kb": peak_rss_kb(), "n": int(sim.data.n)}


def child_baseline(args):
    mechcal, mech, data, d_true = _load(args)
    return {"peak_kb": peak_rss_kb(), "rss_kb": current_rss_kb(), "n": int(data.n)}


def child_calibrate(args):
    import numpy as np

    mechcal, mech, data, d_true = _load(args)
    before_peak, before_rss = peak_rss_kb(), current_rss_kb()
    kw = {} if args.chunk_size is None else {"chunk_size": args.chunk_size}
    times, r = [], None
    peak_after_first = None
    for i in range(args.repeat):
        r = None                       # free the previous result before the next run
        t0 = time.perf_counter()
        r = mechcal.calibrate(mech, data, **kw)
        times.append(time.perf_counter() - t0)
        if i == 0:
            peak_after_first = peak_rss_kb()
    chunk = args.chunk_size
    if chunk is None:
        import inspect

        chunk = inspect.signature(mechcal.calibrate).parameters["chunk_size"].default
    sweeps = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        for start in range(0, data.n, chunk):
            mech.f_and_df_dd(r.d, data.S[start:start + chunk], data.V[start:start + chunk])
        sweeps.append(time.perf_counter() - t0)
    se = r.std_error
    return {
        "times": times, "sweeps": sweeps, "chunk_size": int(chunk),
        "nfev": int(r.nfev), "iterations": int(r.n_iterations), "message": r.message,
        "success": bool(r.success), "rms_um": [float(x) * 1e3 for x in r.residual_rms],
        "max_err_over_se": float(np.max(np.abs(r.d - d_true) / se)),
        "d": [float(x) for x in r.d], "se": [float(x) for x in se],
        "peak_before_kb": before_peak, "rss_before_kb": before_rss,
        "peak_after_first_kb": peak_after_first, "peak_kb": peak_rss_kb(),
    }


def child_scipy(args):
    import numpy as np
    from scipy_harness import Residuals, least_squares_run

    mechcal, mech, data, d_true = _load(args)
    res = Residuals(mech, data)              # unit weights; f and df/dd from one call, cached on x
    before = peak_rss_kb()
    run = least_squares_run(res.f_and_jac, res.x0, method="lm", ftol=1e-10, xtol=1e-10, gtol=1e-10,
                            x_scale="jac", max_nfev=None)
    return {"time": run.time, "nfev": run.nfev, "njev": run.njev, "success": run.success,
            "message": run.message, "rms_um": float(np.sqrt(np.mean(run.fun**2))) * 1e3,
            "d": [float(x) for x in run.x], "peak_before_kb": before, "peak_kb": peak_rss_kb()}


CHILDREN = {"simulate": child_simulate, "baseline": child_baseline, "calibrate": child_calibrate,
            "scipy": child_scipy}


# --------------------------------------------------------------------------- parent
def run_child(kind, args, data_path):
    cmd = [sys.executable, os.path.abspath(__file__), "--child", kind, "--data", data_path,
           "--poses", str(args.poses), "--repeat", str(args.repeat), "--noise", repr(args.noise),
           "--machine-seed", str(args.machine_seed), "--seed", str(args.seed),
           "--target-seed", str(args.target_seed)]
    if args.chunk_size is not None:
        cmd += ["--chunk-size", str(args.chunk_size)]
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"child {kind!r} failed with status {proc.returncode}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["wall"] = wall
    return out


def mb(kb):
    return kb / 1024.0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poses", type=int, default=1_000_000, help="number of simulated poses (default 1e6)")
    ap.add_argument("--repeat", type=int, default=3, help="calibrations in the calibrate process (default 3)")
    ap.add_argument("--chunk-size", type=int, default=None,
                    help="chunk_size of calibrate (default: mechcal's)")
    ap.add_argument("--noise", type=float, default=0.002, help="probing noise, mm (default 0.002)")
    ap.add_argument("--machine-seed", type=int, default=1)
    ap.add_argument("--seed", type=int, default=2, help="noise seed")
    ap.add_argument("--target-seed", type=int, default=0, help="seed of random_targets")
    ap.add_argument("--no-scipy", action="store_true", help="skip the scipy least_squares reference")
    ap.add_argument("--child", choices=sorted(CHILDREN), help=argparse.SUPPRESS)
    ap.add_argument("--data", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)

    if args.child:
        print(json.dumps(CHILDREN[args.child](args)))
        return

    with tempfile.TemporaryDirectory(prefix="mechcal_bench_large_") as tmp:
        path = os.path.join(tmp, "data.npz")
        sim = run_child("simulate", args, path)
        base = run_child("baseline", args, path)
        cal = run_child("calibrate", args, path)
        sp = None if args.no_scipy else run_child("scipy", args, path)

    import numpy as np

    t = np.array(cal["times"])
    sweep = float(np.median(cal["sweeps"]))
    print(f"bench_large: trijoint_900h, {sim['n']:,} random poses in x {X_RANGE}, y {Y_RANGE} mm, "
          f"noise {args.noise * 1e3:g} um, machine_seed {args.machine_seed}")
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}; each job in a fresh subprocess; "
          f"chunk_size {cal['chunk_size']}")
    print(f"mechcal at {git_state(ROOT)}; cpus {os.cpu_count()}, BLAS threads: {blas_threads()}")
    print()
    print("Simulation (process 1)")
    print(f"  random_targets           {sim['t_targets']:8.3f} s")
    print(f"  mechcal.simulate         {sim['t_simulate']:8.3f} s")
    print(f"  peak RSS                 {mb(sim['peak_kb']):8.1f} MB")
    print()
    print(f"Calibration (process 3), {args.repeat} run(s) in one process")
    print(f"  time, median             {np.median(t):8.3f} s   (min {t.min():.3f}, max {t.max():.3f}; "
          f"runs: {', '.join(f'{x:.3f}' for x in t)})")
    print(f"  nfev / iterations        {cal['nfev']:>4d} / {cal['iterations']}   ({cal['message']})")
    print(f"  RMS per iterate [um]     {', '.join(f'{x:.4f}' for x in cal['rms_um'])}")
    print(f"  max |d - d_true| / SE    {cal['max_err_over_se']:8.3f}")
    print(f"  one f_and_df_dd sweep    {sweep:8.3f} s   (median; all poses in chunks of {cal['chunk_size']})")
    floor = cal["nfev"] * sweep
    print(f"  nfev x sweep             {floor:8.3f} s   -> calibrate / (nfev x sweep) = "
          f"{np.median(t) / floor:.2f}  (1.0 = nothing but evaluation)")
    print()
    print("Memory (peak RSS = ru_maxrss of each process)")
    print(f"  {'process':<52}{'peak RSS [MB]':>14}")
    print(f"  {'baseline: import + load mechanism + hold data':<52}{mb(base['peak_kb']):>14.1f}")
    print(f"  {'calibrate: the same, before calibrating':<52}{mb(cal['peak_before_kb']):>14.1f}")
    print(f"  {'calibrate: after the first calibration':<52}{mb(cal['peak_after_first_kb']):>14.1f}")
    print(f"  {'calibrate: after all runs and the sweeps':<52}{mb(cal['peak_kb']):>14.1f}")
    own = cal["peak_after_first_kb"] - base["peak_kb"]
    print(f"  calibration's own share (peak - baseline peak): {mb(own):.1f} MB")
    if sp is not None:
        print()
        print("Reference (process 4): scipy.optimize.least_squares(method='lm'), all poses stacked, "
              "analytic Jacobian")
        dmax = np.max(np.abs(np.array(sp["d"]) - np.array(cal["d"])) / np.array(cal["se"]))
        print(f"  time                     {sp['time']:8.3f} s   nfev {sp['nfev']}, njev {sp['njev']}, "
              f"success {sp['success']}")
        print(f"  final RMS [um]           {sp['rms_um']:8.4f}   (mechcal {cal['rms_um'][-1]:.4f}); "
              f"max |d_scipy - d_mechcal| / SE = {dmax:.2e}")
        print(f"  peak RSS                 {mb(sp['peak_kb']):8.1f} MB   (own share "
              f"{mb(sp['peak_kb'] - base['peak_kb']):.1f} MB)")
        print(f"  ratio mechcal / scipy    time {np.median(t) / sp['time']:.3f}, "
              f"peak RSS {cal['peak_after_first_kb'] / sp['peak_kb']:.3f}")
    print()
    ok_t = np.median(t) <= 10.0
    ok_m = mb(cal["peak_after_first_kb"]) <= 500.0
    print(f"AIMS: time {np.median(t):.2f} s <= 10 s: {'yes' if ok_t else 'NO'};  "
          f"peak RSS {mb(cal['peak_after_first_kb']):.0f} MB <= 500 MB: {'yes' if ok_m else 'NO'}")


if __name__ == "__main__":
    main()

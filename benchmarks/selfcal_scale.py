"""Benchmark: hexapod self-calibration at 10^3, 10^4, 10^5 poses: time, peak memory, scipy beside it.

The 7-leg hexapod, legs only (every pose unmeasured), tilts ±0.3 rad, x, y in
±100 mm, z 650-800 mm, 1 um leg noise (``machine_seed=1``, ``seed=2``).

Memory: every job runs in a fresh subprocess and reports
``resource.getrusage(RUSAGE_SELF).ru_maxrss`` at its end:

* ``baseline``: import mechcal, load the mechanism, simulate and hold the data;
* ``mechcal``: the same, then one ``mechcal.calibrate`` (default gauge: minimum-norm);
* ``mechcal-fixed``: the same with the 12 gauge parameters fixed at nominal;
* ``scipy``: the same data, ``scipy.optimize.least_squares`` (method 'trf',
  ``x_scale='jac'``, analytic sparse Jacobian as a CSR matrix, ``tr_solver='lsmr'``)
  on the stacked problem: 37 free parameters (the same 12 fixed) + 6 per pose;
* ``numpy-gn``: the independent reference, benchmarks/selfcal_reference.py: a
  hand-written numpy model of the legs and a joint Gauss-Newton whose every
  iteration eliminates the poses by one batched Schur complement.

Time: in this process, all sizes and solvers interleaved, ``--repeat`` rounds
(after one warm-up call), medians; ratios to the 10^3-pose time, to scipy and
to the numpy Gauss-Newton.  Every solver starts at the nominal design with the
poses of its forward kinematics and is checked to reach mechcal's cost and d.

Targets: 10^4 poses in <= 2 s and <= 300 MB peak (the whole process); time
about linear in the number of poses; mechcal-fixed <= 1.0x the numpy
Gauss-Newton at 10^4 poses (HEADLINE) and < 1 GB peak at 10^5 poses.  If the time or memory target is
missed, a subprocess profiles one 10^4-pose calibration: cProfile (functions),
line_profiler (lines of mechcal's self-calibration path) and tracemalloc
(the transient peak of each function above its entry level).

Run from the repository root::

    python benchmarks/selfcal_scale.py [--quick] [--repeat 3] [--sizes 1000,10000,100000]
"""

from __future__ import annotations

import argparse
import json
import linecache
import os
import resource
import subprocess
import sys
import time

import numpy as np
import selfcal_reference as ref
from selfcal_common import GAUGE_HOLD, LEG_SIGMA, SIGMA, header, hexapod7, mechcal, poses, quiet, self_data

HERE = os.path.dirname(os.path.abspath(__file__))
TARGET_N, TARGET_S, TARGET_MB = 10_000, 2.0, 300.0
#: mechcal-fixed / numpy-gn at TARGET_N poses; peak memory (MB) of mechcal-fixed at BIG_N poses.
TARGET_RATIO, BIG_N, BIG_MB = 1.0, 100_000, 1024.0
#: lsmr tolerances of scipy's trust-region steps: with the defaults (1e-6 ... ) trf needs thousands of
#: evaluations on this ill-conditioned problem and stops short of the optimum (see the report).
LSMR = {"atol": 1e-12, "btol": 1e-12, "regularize": False}


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def build(mech, n):
    sim = mechcal.simulate(mech, poses(n, tilt=0.3, seed=0), encoder_noise=LEG_SIGMA, machine_seed=1, seed=2)
    return self_data(sim, mech)


def run_mechcal(mech, data, fixed=False):
    return quiet(mechcal.calibrate, mech, data, sigma=SIGMA, fixed=GAUGE_HOLD if fixed else None)


class Stacked:
    """The stacked least-squares problem for scipy: x = [37 free parameters, 6 per pose]."""

    def __init__(self, mech, data):
        import scipy.sparse as sp

        self.sp = sp
        self.mech, self.S = mech, data.S
        self.free = ~np.isin(mech.parameter_names, GAUGE_HOLD)
        self.idx = np.flatnonzero(self.free)
        n, m, q, k = data.n, mech.shape["m"], mech.shape["q"], self.idx.size
        self.n, self.m, self.q, self.k = n, m, q, k
        # CSR, row by row (pose j, leg i): the k free parameters' columns, then the pose's q columns;
        # the values are then just [Jd_free | Jv] flattened in C order.
        cols = np.concatenate([np.broadcast_to(np.arange(k), (n, k)),
                               k + q * np.arange(n)[:, None] + np.arange(q)[None, :]], axis=1)
        self.indices = np.broadcast_to(cols[:, None, :], (n, m, k + q)).ravel().astype(np.int32)
        self.indptr = np.arange(0, n * m * (k + q) + 1, k + q, dtype=np.int64)
        self.shape = (n * m, k + n * q)

    def unpack(self, x):
        d = self.mech.nominal.copy()
        d[self.idx] = x[:self.k]
        return d, x[self.k:].reshape(self.n, self.q)

    def fun(self, x):
        d, V = self.unpack(x)
        return self.mech.f(d, self.S, V).ravel() / LEG_SIGMA

    def jac(self, x):
        d, V = self.unpack(x)
        _, Jd, _, Jv = self.mech.derivatives(d, self.S, V)
        vals = np.concatenate([Jd[:, :, self.idx], Jv], axis=2).ravel() / LEG_SIGMA
        return self.sp.csr_matrix((vals, self.indices, self.indptr), shape=self.shape)

    def solve(self):
        from scipy.optimize import least_squares

        V0 = self.mech.forward(self.mech.nominal, self.S)
        x0 = np.r_[self.mech.nominal[self.idx], V0.ravel()]
        sol = least_squares(self.fun, x0, jac=self.jac, method="trf", x_scale="jac", tr_solver="lsmr",
                            tr_options=LSMR, ftol=1e-10, xtol=1e-10, gtol=1e-10)
        d, V = self.unpack(sol.x)
        return d, V, sol


def run_reference(mech, data):
    """The numpy Gauss-Newton from the nominal design: ``(d, V, cost, linearisations)``.

    With one BLAS thread, as mechcal's calls run by default (``MECHCAL_BLAS_THREADS``): the same
    resources for both (on a busy machine OpenBLAS's spinning threads slow either several-fold).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return ref.solve(mech.nominal, data.S, LEG_SIGMA, ~np.isin(mech.parameter_names, GAUGE_HOLD))


def cost_of(mech, d, S, V):
    """0.5 x the whitened sum of squares (scipy's ``cost``)."""
    return 0.5 * float(np.sum((mech.f(d, S, V) / LEG_SIGMA) ** 2))


def reference_report(mech, datas, results, med, times):
    """The numpy Gauss-Newton beside mechcal-fixed: its Jacobians' check, the ratios, the same solution."""
    n0 = min(datas)
    S = datas[n0].S[:200]
    d = mech.nominal + np.random.default_rng(3).uniform(-0.5, 0.5, mech.nominal.size)
    V = ref.forward(d, S)
    e_d, e_v = ref.jacobian_check(d, S, V)
    f_diff = np.abs(ref.legs_model(d, S, V, False) - mech.f(d, S, V)).max()
    print(f"\nnumpy Gauss-Newton (benchmarks/selfcal_reference.py): its df/dd and df/dv against central "
          f"differences\n(200 poses, a perturbed design): max relative column error {e_d:.1e} (df/dd), "
          f"{e_v:.1e} (df/dv) (target < 1e-6: {'PASS' if max(e_d, e_v) < 1e-6 else 'FAIL'}); its legs "
          f"against mechcal's f: max |diff| {f_diff:.1e} mm")
    print(f"  {'poses':>7}  {'fixed s':>8} {'numpy-gn s':>10} {'fixed/gn':>8}  {'gn lin.':>7} "
          f"{'mc iters':>8}  {'cost numpy-gn':>14} {'rel. diff':>10}  {'max|dd| um':>10} {'max|dd|/SE':>10}")
    for n in sorted(datas):
        r = results[("mechcal-fixed", n)]
        d_g, V_g, c_g, nlin = results[("numpy-gn", n)]
        c_m = ref.cost(r.d, datas[n].S, r.outputs.value, LEG_SIGMA)   # mechcal's solution, the reference's f
        dd = np.abs(d_g - r.d)[r.free]
        tf, tg = med[("mechcal-fixed", n)], med[("numpy-gn", n)]
        print(f"  {n:7d}  {tf:8.3f} {tg:10.3f} {tf / tg:8.2f}  {nlin:7d} {r.n_iterations:8d}  {c_g:14.6f} "
              f"{(c_m - c_g) / c_g:10.1e}  {1e3 * dd.max():10.2e} {np.max(dd / r.std_error[r.free]):10.1e}"
              f"{'' if abs(c_m - c_g) <= 1e-9 * c_g else '  COST DIFFERS > 1e-9'}")
    for n in sorted(datas):
        print(f"  (at {n}: mechcal-fixed rounds " + ", ".join(f"{x:.2f}" for x in times[("mechcal-fixed", n)])
              + " s; numpy-gn " + ", ".join(f"{x:.2f}" for x in times[("numpy-gn", n)]) + " s)")


# ---------------------------------------------------------------------------- subprocess jobs
def child(kind, n):
    t0 = time.perf_counter()
    mech = hexapod7()
    data = build(mech, n)
    out = {"kind": kind, "n": n, "build_s": time.perf_counter() - t0}
    t = time.perf_counter()
    if kind in ("mechcal", "mechcal-fixed"):
        r = run_mechcal(mech, data, fixed=kind == "mechcal-fixed")
        out.update(rank=r.rank, verdict=r.verdict.code, nfev=r.nfev)
    elif kind == "scipy":
        _, _, sol = Stacked(mech, data).solve()
        out.update(nfev=sol.nfev, status=int(sol.status))
    elif kind == "numpy-gn":
        out["nfev"] = run_reference(mech, data)[3]
    elif kind == "time":                  # warm up, then time two calibrations
        run_mechcal(mech, build(mech, 1000))
        ts = []
        for _ in range(2):
            t = time.perf_counter()
            run_mechcal(mech, data)
            ts.append(time.perf_counter() - t)
        out["times"] = ts
    elif kind != "baseline":
        raise SystemExit(f"unknown job {kind}")
    out["time_s"] = time.perf_counter() - t
    out["peak_mb"] = peak_mb()
    print("RESULT " + json.dumps(out))


def spawn(args, **env_extra):
    env = {**os.environ, **env_extra}
    p = subprocess.run([sys.executable, os.path.abspath(__file__), *args], capture_output=True, text=True,
                       env=env)
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"job {args} failed:\n{p.stdout}\n{p.stderr}")


# ---------------------------------------------------------------------------- profile
PROFILED = [("mechcal.core.poses", "solve_outputs"), ("mechcal.core.poses", "project"),
            ("mechcal.core.poses", "whitener"), ("mechcal.core.poses", "covariance"),
            ("mechcal.core.poses", "_reduced_qr"), ("mechcal.core.poses", "output_covariance"),
            ("mechcal.core.problem", "CalibrationProblem.linearize"),
            ("mechcal.core.problem", "CalibrationProblem._whitened"),
            ("mechcal.core.problem", "CalibrationProblem.estimate_outputs"),
            ("mechcal.core.problem", "CalibrationProblem.output_estimates"),
            ("mechcal.core.problem", "CalibrationProblem.residuals"),
            ("mechcal.core.calibrate", "solve"), ("mechcal.core.calibrate", "make_result"),
            ("mechcal.core.calibrate", "_estimated_outputs"), ("mechcal.core.calibrate", "_invariants"),
            ("mechcal.core.solver", "gauss_newton")]


def _resolve(modname, qual):
    import importlib

    obj = importlib.import_module(modname)
    owner = None
    for part in qual.split("."):
        owner, obj = obj, getattr(obj, part)
    return owner, qual.split(".")[-1], obj


def profile_child(n):
    import cProfile
    import io
    import pstats
    import tracemalloc

    mech = hexapod7()
    data = build(mech, n)
    run_mechcal(mech, data)                          # warm (imports, caches)
    print(f"PROFILE of one mechcal.calibrate, {n} poses, default gauge")
    pr = cProfile.Profile()
    t = time.perf_counter()
    pr.enable()
    run_mechcal(mech, data)
    pr.disable()
    print(f"  (under cProfile: {time.perf_counter() - t:.2f} s)")
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(18)
    print("\ncProfile, by own time (top 18):")
    print("\n".join(ln for ln in s.getvalue().splitlines() if ln.strip())[-2600:])
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("cumulative").print_stats(22)
    print("\ncProfile, by cumulative time (top 22):")
    print("\n".join(ln for ln in s.getvalue().splitlines() if ln.strip())[-3400:])

    try:
        from line_profiler import LineProfiler
    except ImportError:
        LineProfiler = None
    if LineProfiler is not None:
        lp = LineProfiler()
        for mod, qual in PROFILED:
            lp.add_function(_resolve(mod, qual)[2])
        lp.add_function(mech._code.f)
        lp.add_function(mech._code.jacobians)
        lp.runcall(run_mechcal, mech, data)
        st = lp.get_stats()
        rows = []
        total = 0.0
        for (fname, _, func), lines in st.timings.items():
            for lineno, hits, tm in lines:
                rows.append((tm * st.unit, hits, fname, lineno, func))
        for (fname, _, func), lines in st.timings.items():
            if func in ("solve",) and fname.endswith("calibrate.py"):
                total = sum(tm for _, _, tm in lines) * st.unit
        rows.sort(reverse=True)
        print(f"\nline_profiler, the 25 most expensive lines (mechcal.core.calibrate.solve total "
              f"{total:.2f} s; times include callees):")
        for tm, hits, fname, lineno, func in rows[:25]:
            src = linecache.getline(fname, lineno).strip()[:88]
            where = os.path.relpath(fname, os.path.dirname(HERE)) if fname.startswith(os.path.dirname(HERE)) \
                else os.path.basename(fname)
            print(f"  {tm:7.3f} s {hits:5d}x  {where}:{lineno} ({func})  {src}")

    # tracemalloc: each wrapped function's transient peak above its entry level (numpy's buffers
    # are traced).  Nested calls: the tracemalloc peak is reset at each entry and the outer
    # frame's running peak kept on a stack.
    stack, peaks = [], {}

    def wrap(name, fn):
        def inner(*a, **kw):
            cur, pk = tracemalloc.get_traced_memory()
            if stack:
                stack[-1][1] = max(stack[-1][1], pk)
            stack.append([cur, 0])
            tracemalloc.reset_peak()
            try:
                return fn(*a, **kw)
            finally:
                _, pk2 = tracemalloc.get_traced_memory()
                entry, inner_max = stack.pop()
                top = max(pk2, inner_max)
                if stack:
                    stack[-1][1] = max(stack[-1][1], top)
                peaks[name] = max(peaks.get(name, 0), top - entry)
        return inner

    import mechcal.api
    import mechcal.core.calibrate
    import mechcal.core.poses
    import mechcal.core.problem
    import mechcal.core.solver

    saved, wrapped = [], {}
    for mod, qual in PROFILED:
        owner, attr, fn = _resolve(mod, qual)
        saved.append((owner, attr, fn))
        wrapped[id(fn)] = wrap(qual, fn)
        setattr(owner, attr, wrapped[id(fn)])
    # Functions imported by name into other modules: patch those references too.
    for m_ in (mechcal.api, mechcal.core.calibrate, mechcal.core.problem, mechcal.core.solver):
        for attr, val in list(vars(m_).items()):
            if id(val) in wrapped and callable(val):
                saved.append((m_, attr, val))
                setattr(m_, attr, wrapped[id(val)])
    tracemalloc.start()
    wrap("mechcal.calibrate (all)", run_mechcal)(mech, data)
    tracemalloc.stop()
    for owner, attr, fn in reversed(saved):
        setattr(owner, attr, fn)
    print("\ntracemalloc (numpy buffers are traced): per function, its largest transient peak of traced "
          "memory above\nits entry level (includes callees; the first line is the whole calibration):")
    for name, v in sorted(peaks.items(), key=lambda kv: -kv[1]):
        print(f"  {v / 2**20:8.1f} MB  {name}")
    print(f"  (this profile job's own peak RSS, {peak_mb():.0f} MB, is inflated by the profilers' "
          f"bookkeeping)")


# ---------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="300, 1000, 3000 poses, 2 repeats (< 1 min)")
    ap.add_argument("--sizes", default=None, help="comma-separated pose counts (default 1000,10000,100000)")
    ap.add_argument("--scipy-max", type=int, default=None, help="largest size scipy runs at (default 10000)")
    ap.add_argument("--repeat", type=int, default=None, help="timed rounds (default 5)")
    ap.add_argument("--scipy-repeat", type=int, default=2,
                    help="rounds in which scipy runs at >= 10^4 poses (it takes minutes there)")
    ap.add_argument("--thread-rounds", type=int, default=None,
                    help="rounds of the OPENBLAS_NUM_THREADS=1 vs default comparison (default 3)")
    ap.add_argument("--profile", action="store_true", help="profile the 10^4 calibration even if on target")
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child == "profile":
        profile_child(args.n)
        return 0
    if args.child:
        child(args.child, args.n)
        return 0
    sizes = [int(s) for s in args.sizes.split(",")] if args.sizes else (
        [300, 1000, 3000] if args.quick else [1000, 10_000, 100_000])
    scipy_max = args.scipy_max or (300 if args.quick else 10_000)
    repeat = args.repeat or (2 if args.quick else 5)

    header("selfcal_scale: hexapod (7 legs) self-calibration, time and peak memory vs number of poses")
    print(f"sizes {sizes}; scipy least_squares(trf, sparse analytic jac, lsmr {LSMR}) up to {scipy_max}; "
          f"{repeat} timed rounds, interleaved")

    # ------------------------------------------------------------------ memory (fresh subprocesses)
    print("\nPeak memory (ru_maxrss of a fresh process per job; MB)")
    mem = {}
    for n in sizes:
        kinds = ["baseline", "mechcal", "mechcal-fixed", "numpy-gn"] + (["scipy"] if n <= scipy_max else [])
        for kind in kinds:
            mem[(kind, n)] = spawn(["--child", kind, "--n", str(n)])
            sys.stderr.write(f"  memory job {kind} n={n}: {mem[(kind, n)]['peak_mb']:.0f} MB\n")
    print(f"  {'poses':>7}  {'baseline':>8}  {'mechcal':>8} {'(own)':>7}  {'fixed':>8} {'(own)':>7}  "
          f"{'numpy-gn':>8} {'(own)':>7}  {'scipy':>8} {'(own)':>7}")
    for n in sizes:
        b = mem[("baseline", n)]["peak_mb"]
        row = f"  {n:7d}  {b:8.0f}"
        for kind in ("mechcal", "mechcal-fixed", "numpy-gn", "scipy"):
            if (kind, n) in mem:
                v = mem[(kind, n)]["peak_mb"]
                row += f"  {v:8.0f} {v - b:+7.0f}"
            else:
                row += f"  {'-':>8} {'':>7}"
        print(row)

    # ------------------------------------------------------------------ time (interleaved)
    mech = hexapod7()
    datas = {n: build(mech, n) for n in sizes}
    stacked = {n: Stacked(mech, datas[n]) for n in sizes if n <= scipy_max}
    run_mechcal(mech, datas[sizes[0]])                       # warm-up
    run_mechcal(mech, datas[sizes[0]], fixed=True)
    run_reference(mech, datas[sizes[0]])
    times = {}
    results = {}
    jobs = []
    for n in sizes:
        jobs += [("mechcal", n), ("mechcal-fixed", n), ("numpy-gn", n)]
        if n <= scipy_max:
            jobs.append(("scipy", n))
    for rnd in range(repeat):
        order = jobs[rnd % len(jobs):] + jobs[:rnd % len(jobs)]         # rotate the order per round
        for kind, n in order:
            if kind == "scipy" and n >= 10_000 and rnd >= args.scipy_repeat:
                continue
            t = time.perf_counter()
            if kind == "scipy":
                out = stacked[n].solve()
            elif kind == "numpy-gn":
                out = run_reference(mech, datas[n])
            else:
                out = run_mechcal(mech, datas[n], fixed=kind == "mechcal-fixed")
            times.setdefault((kind, n), []).append(time.perf_counter() - t)
            results[(kind, n)] = out
            sys.stderr.write(f"  round {rnd + 1}/{repeat} {kind} n={n}: {times[(kind, n)][-1]:.2f} s\n")
    med = {k: float(np.median(v)) for k, v in times.items()}
    n0 = sizes[0]
    mins = {k: float(np.min(v)) for k, v in times.items()}
    print(f"\nWall time (median of {repeat} interleaved rounds, and the fastest round; s) and scaling"
          f" (scipy at >= 10^4 poses: {min(repeat, args.scipy_repeat)} rounds)")
    print(f"  {'poses':>7}  {'mechcal':>8} {'(min)':>7} {'us/pose':>8} {'t/t(' + str(n0) + ')':>10} "
          f"{'(min)':>6} {'(n/n0)':>7}  {'iters':>5}  {'fixed':>7}  {'scipy':>8} {'nfev':>5}  "
          f"{'scipy/fixed':>11}")
    for n in sizes:
        t = med[("mechcal", n)]
        r = results[("mechcal", n)]
        row = (f"  {n:7d}  {t:8.3f} {mins[('mechcal', n)]:7.3f} {1e6 * t / n:8.1f} "
               f"{t / med[('mechcal', n0)]:10.2f} {mins[('mechcal', n)] / mins[('mechcal', n0)]:6.2f} "
               f"{n / n0:7.0f}  {r.n_iterations:5d}")
        if n <= scipy_max:
            tf, ts = med[("mechcal-fixed", n)], med[("scipy", n)]
            row += f"  {tf:7.3f}  {ts:8.2f} {results[('scipy', n)][2].nfev:5d}  {ts / tf:11.1f}"
        print(row)
    for n in sizes:
        spread = ", ".join(f"{x:.2f}" for x in times[("mechcal", n)])
        print(f"  (mechcal at {n}: rounds {spread} s)")

    print("\nSame solution (fixed gauge: both solvers hold the same 12 parameters at nominal)")
    print(f"  {'poses':>7}  {'cost mechcal':>13} {'cost scipy':>13} {'rel. diff':>10}  {'max|dd|/SE':>10} "
          f"{'max|dd| um':>10}  {'inv. default vs fixed (max |.|/SE)':>34}")
    for n in sizes:
        if n > scipy_max:
            continue
        r = results[("mechcal-fixed", n)]
        d_s, V_s, sol = results[("scipy", n)]
        S = datas[n].S
        cm, cs = cost_of(mech, r.d, S, r.outputs.value), cost_of(mech, d_s, S, V_s)
        free = r.free
        dd = np.abs(d_s - r.d)[free]
        rd = results[("mechcal", n)]
        inv_diff = np.max(np.abs(rd.invariants.values - r.invariants.values) / r.invariants.std_error)
        dd_se = np.max(dd / r.std_error[free])
        print(f"  {n:7d}  {cm:13.6f} {cs:13.6f} {(cs - cm) / cm:10.1e}  {dd_se:10.1e} "
              f"{1e3 * dd.max():10.2e}  {inv_diff:34.1e}")

    reference_report(mech, datas, results, med, times)

    # ------------------------------------------------------------------ BLAS threads
    cap = 1000 if args.quick else TARGET_N
    n_thr = TARGET_N if TARGET_N in sizes else max(n for n in sizes if n <= cap)
    rounds = args.thread_rounds or (1 if args.quick else 3)
    thr = {"default": [], "1": []}
    for rnd in range(rounds):
        for label in (("default", "1") if rnd % 2 == 0 else ("1", "default")):
            extra = {} if label == "default" else {"OPENBLAS_NUM_THREADS": "1"}
            thr[label] += spawn(["--child", "time", "--n", str(n_thr)], **extra)["times"]
            sys.stderr.write(f"  threads {label} round {rnd + 1}: {thr[label][-2:]}\n")
    t_def, t_one = np.median(thr["default"]), np.median(thr["1"])
    print(f"\nBLAS threads ({n_thr} poses, fresh processes, {rounds} interleaved rounds x 2 calls): "
          f"default {t_def:.2f} s (min {min(thr['default']):.2f}), OPENBLAS_NUM_THREADS=1 {t_one:.2f} s "
          f"(min {min(thr['1']):.2f}); ratio default/1-thread {t_def / t_one:.2f}")

    t_target = med[("mechcal", TARGET_N)] if ("mechcal", TARGET_N) in med else None
    m_target = mem[("mechcal", TARGET_N)]["peak_mb"] if ("mechcal", TARGET_N) in mem else None
    print()
    if t_target is not None:
        ok_t, ok_m = t_target <= TARGET_S, m_target <= TARGET_MB
        print(f"TARGETS at 10^4 poses: time {t_target:.2f} s (<= {TARGET_S} s): "
              f"{'PASS' if ok_t else 'FAIL'}; "
              f"peak {m_target:.0f} MB (<= {TARGET_MB:.0f} MB): {'PASS' if ok_m else 'FAIL'}")
    big = [n for n in sizes if n > n0]
    lin = ", ".join(f"t({n})/t({n0}) = {med[('mechcal', n)] / med[('mechcal', n0)]:.1f} for n ratio {n // n0}"
                    for n in big)
    print(f"SCALING: {lin}")
    if ("mechcal-fixed", TARGET_N) in med:
        ratio = med[("mechcal-fixed", TARGET_N)] / med[("numpy-gn", TARGET_N)]
        print(f"HEADLINE: {TARGET_N} poses, mechcal-fixed / numpy-GN = {ratio:.2f} "
              f"(target <= {TARGET_RATIO}: {'PASS' if ratio <= TARGET_RATIO else 'FAIL'}); mechcal-fixed "
              f"{med[('mechcal-fixed', TARGET_N)]:.3f} s, numpy-GN {med[('numpy-gn', TARGET_N)]:.3f} s "
              f"(medians of {len(times[('numpy-gn', TARGET_N)])} interleaved rounds)")
    if ("mechcal-fixed", BIG_N) in mem:
        pk = mem[("mechcal-fixed", BIG_N)]["peak_mb"]
        print(f"MEMORY: {BIG_N} poses, mechcal-fixed peak RSS of the whole process {pk:.0f} MB (target < "
              f"{BIG_MB:.0f} MB: {'PASS' if pk < BIG_MB else 'FAIL'}); numpy-GN "
              f"{mem[('numpy-gn', BIG_N)]['peak_mb']:.0f} MB")
    need = t_target is not None and (not ok_t or not ok_m)
    if (need or args.profile) and not args.no_profile and TARGET_N in sizes:
        print("\n" + "=" * 100)
        p = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", "profile", "--n",
                            str(TARGET_N)], capture_output=True, text=True)
        print(p.stdout)
        if p.returncode:
            print(p.stderr[-3000:])
    return 0


if __name__ == "__main__":
    sys.exit(main())

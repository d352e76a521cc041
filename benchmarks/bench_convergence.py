"""Benchmark: does mechcal's solver converge from the design as users have it?  300 serial arms, beside scipy.

Cases (``convergence_cases.py``): five serial_mdh families of 6 to 9 joints
(UR10-like 6R with joints 2-3-4 parallel, an industrial 6R, a 7R, a
mobile manipulator PRRRRRRR, a 9-joint arm with a 2-joint torso), each measured
in position or in pose, 20-60 poses, 0.5 mm / 1 mrad noise, and a true
machine off its design by a base frame up to 0.5 m and 45 deg, a tool point
up to 0.2 m, joint offsets ±0.1 rad and lengths ±5 mm; seeded per case.

Per case every solver works on the same free set, the identifiable set
mechcal chooses at the design (``identifiable_subset(mech, data,
sigma=...).kept``), and on the same residuals whitened by the stated sigma:

* ``design``: ``mechcal.calibrate(mech, data, free=kept, sigma=...)`` (with
  ``initial="design"`` where mechcal has the keyword);
* ``auto``: the same with ``initial="auto"`` (n/a where mechcal lacks it);
* ``lm``, ``trf``: ``scipy.optimize.least_squares`` through
  ``scipy_harness.py`` from the design, analytic Jacobian, ``x_scale='jac'``,
  ``ftol = xtol = gtol = 1e-12``, ``max_nfev=1000``.

Every final ``d`` is judged by one cost, recomputed by the harness: the
whitened residual sum of squares.  A run has converged when its cost is at
most ``(1 + 1e-9)`` times the least cost any run found on the case.

Targets: (i) ``design`` converges on at least as many cases as ``lm``;
(ii) ``auto`` on at least as many as the better of ``lm`` and ``trf``;
(iii) every case mechcal does not converge on ends with a non-convergence
status (``not result.success``) and a verdict saying so (naming that status),
and no verdict names "the worst poses after the fit" on a case a solver
converged on.

Run from the repository root::

    python benchmarks/bench_convergence.py [--quick] [--cases 300] [--seed 1] [--jobs 1] [--csv PATH]
        [--step-control lm|dogleg] [--max-iterations N] [--offsets magnitude|per-axis|extreme]
        [--free-set design|truth]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # see the README: BLAS threads on a busy 2-CPU machine

import argparse  # noqa: E402
import csv  # noqa: E402
import inspect  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [p for p in (HERE, os.path.dirname(HERE)) if p not in sys.path]

from _common import blas_threads, git_state  # noqa: E402
from convergence_cases import COMBOS, FAMILIES, MEASURES, OFFSETS, combo_of, design_of, make_case  # noqa: E402
from scipy_harness import Residuals, check_model, independent_model, least_squares_run, whitened_cost  # noqa: E402

import mechcal  # noqa: E402
from mechcal.core.identifiability import identifiable_subset  # noqa: E402
from mechcal.core.verdict import explains_limit  # noqa: E402

SOLVERS = ("design", "auto", "lm", "trf")
LABELS = {"design": "mechcal initial=design", "auto": "mechcal initial=auto", "lm": "scipy lm",
          "trf": "scipy trf"}
MECHCAL = ("design", "auto")
REL = 1e-9
SCIPY_TOL = 1e-12
MAX_NFEV = 1000
WORST = "the worst poses after the fit"
_MECHS: dict = {}


def calibrate_keywords() -> set:
    return set(inspect.signature(mechcal.calibrate).parameters)


def mechanism(family, measure):
    """The family's arm (one per process)."""
    key = (family, measure)
    if key not in _MECHS:
        if "ur10" not in _MECHS:
            _MECHS["ur10"] = dict(mechcal.load_mechanism("serial_mdh").design.nominal)
        _MECHS[key] = mechcal.load_mechanism("serial_mdh", design=design_of(family, measure, _MECHS["ur10"]))
    return _MECHS[key]


def _first_line(exc) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}: {text}"[:300]


def run_mechcal(mech, case, kept_names, initial, opts) -> dict:
    kw = {} if initial == "design" and not opts["has_initial"] else {"initial": initial}
    if opts["step_control"]:
        kw["step_control"] = opts["step_control"]
    if opts["max_iterations"]:
        kw["max_iterations"] = opts["max_iterations"]
    t = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = mechcal.calibrate(mech, case.data, free=kept_names, sigma=case.sigma, **kw)
    except Exception as exc:               # noqa: BLE001 - a refusal is a result of the case
        return {"time_s": time.perf_counter() - t, "error": _first_line(exc), "cost": float("inf"),
                "iterations": "", "nfev": "", "status": "error", "success": 0, "verdict": "error",
                "says_not_converged": 0, "worst_poses": 0, "rss_reported": ""}
    elapsed = time.perf_counter() - t
    text = r.verdict.text()
    says = (not r.success) and r.verdict.code != "explains" and r.status.message in text
    return {"time_s": elapsed, "error": "", "cost": whitened_cost(mech, case.data, r.d, case.sigma),
            "iterations": r.n_iterations, "nfev": r.nfev, "status": r.status.name, "success": int(r.success),
            "verdict": r.verdict.code, "says_not_converged": int(says), "worst_poses": int(WORST in text),
            "rss_reported": float(r.history[-1].lin.rss)}


def run_scipy(mech, case, kept, method) -> dict:
    res = Residuals(mech, case.data, kept, case.sigma)
    tol = dict(ftol=SCIPY_TOL, xtol=SCIPY_TOL, gtol=SCIPY_TOL)
    run = least_squares_run(res.f_and_jac, res.x0, method=method, x_scale="jac", max_nfev=MAX_NFEV,
                            report_cost=False, **tol)
    return {"time_s": run.time, "error": run.error or "", "iterations": run.njev, "nfev": run.nfev,
            "status": run.status, "cost": whitened_cost(mech, case.data, res.full(run.x), case.sigma)}


def run_case(job) -> dict:
    index, seed, opts = job
    family, measure = combo_of(index)
    mech = mechanism(family, measure)
    case = make_case(mech, family, measure, index, seed, opts["offsets"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        at = None if opts["free_set"] == "design" else case.d_true
        rep = identifiable_subset(mech, case.data, sigma=case.sigma, d=at)
    n_eq = case.data.n * len(mech.constraint_names)
    row = {"case": index, "family": family, "joints": "".join(mech.joints), "measure": measure,
           "n_poses": case.data.n, "n_equations": n_eq, "n_params": len(mech.parameter_names),
           "n_free": int(rep.kept.sum()), "base_offset_mm": round(case.base_mm, 3),
           "base_angle_deg": round(case.base_deg, 3), "tool_offset_mm": round(case.tool_mm, 3),
           "cost_nominal": whitened_cost(mech, case.data, mech.nominal, case.sigma),
           "cost_truth": whitened_cost(mech, case.data, case.d_true, case.sigma)}
    out = {"design": run_mechcal(mech, case, rep.kept_names, "design", opts),
           "auto": (run_mechcal(mech, case, rep.kept_names, "auto", opts) if opts["has_initial"] else None),
           "lm": run_scipy(mech, case, rep.kept, "lm"), "trf": run_scipy(mech, case, rep.kept, "trf")}
    best = min(o["cost"] for o in out.values() if o is not None)
    dof = n_eq - int(rep.kept.sum())
    row["cost_best"] = best
    row["best_within_noise"] = int(np.isfinite(best) and dof > 0
                                   and np.sqrt(best / dof) <= explains_limit(dof))
    for s in SOLVERS:
        o = out[s]
        if o is None:
            row.update({f"{s}_{k}": "n/a" for k in _fields(s)})
            continue
        o["converged"] = int(np.isfinite(o["cost"]) and o["cost"] <= (1 + REL) * best)
        row.update({f"{s}_{k}": o[k] for k in _fields(s)})
    return row


def _fields(s):
    common = ["converged", "cost", "iterations", "nfev", "time_s", "status"]
    if s in MECHCAL:
        return common + ["success", "verdict", "says_not_converged", "worst_poses", "rss_reported", "error"]
    return common + ["error"]


# ---------------------------------------------------------------------------- report
def _count(rows, s, where=lambda r: True):
    sel = [r for r in rows if where(r)]
    if not sel or sel[0][f"{s}_converged"] == "n/a":
        return None, len(sel)
    return sum(int(r[f"{s}_converged"]) for r in sel), len(sel)


def _cell(k, n, width=11):
    return f"{'n/a':>{width}}" if k is None else f"{f'{k}/{n}':>{width}}"


def summary(rows):
    groups = [("all", lambda r: True)] + [(m, lambda r, m=m: r["measure"] == m) for m in MEASURES] + [
        (f, lambda r, f=f: r["family"] == f) for f in FAMILIES]
    print(f"\nConverged (final whitened cost <= (1 + {REL:g}) x the least any run found on the case)")
    print(f"  {'solver':<24}" + "".join(f"{g:>11}" for g, _ in groups))
    for s in SOLVERS:
        print(f"  {LABELS[s]:<24}" + "".join(_cell(*_count(rows, s, w)) for _, w in groups))
    print("\n  by family and measurement")
    print(f"  {'family':<9}{'joints':<11}{'measure':<10}{'cases':>6}" + "".join(f"{s:>8}" for s in SOLVERS)
          + f"{'best fit within noise':>23}")
    for fam, meas in COMBOS:
        sel = [r for r in rows if (r["family"], r["measure"]) == (fam, meas)]
        if not sel:
            continue
        cells = "".join(f"{'n/a' if k is None else k:>8}"
                        for k, _ in (_count(sel, s) for s in SOLVERS))
        print(f"  {fam:<9}{FAMILIES[fam]['joints']:<11}{meas:<10}{len(sel):>6}{cells}"
              f"{sum(r['best_within_noise'] for r in sel):>23}")
    print("\nIterations, evaluations and time per solve, median over all cases (over the converged ones)")
    print(f"  {'solver':<24}{'iterations':>16}{'nfev':>14}{'time ms':>18}")
    for s in SOLVERS:
        if rows[0][f"{s}_converged"] == "n/a":
            print(f"  {LABELS[s]:<24}{'n/a':>16}{'n/a':>14}{'n/a':>18}")
            continue

        it = f"{_median(rows, s, 'iterations', False)} ({_median(rows, s, 'iterations', True)})"
        nf = f"{_median(rows, s, 'nfev', False)} ({_median(rows, s, 'nfev', True)})"
        tm = f"{_median(rows, s, 'time_s', False, 1e3)} ({_median(rows, s, 'time_s', True, 1e3)})"
        print(f"  {LABELS[s]:<24}{it:>16}{nf:>14}{tm:>18}")
    print("  (mechcal: iterations = accepted steps, nfev = linearisations; scipy: iterations = njev, "
          "nfev = residual evaluations;\n   time: wall time of the call on this shared machine: compare "
          "within a run)")
    for s in MECHCAL:
        if rows[0][f"{s}_converged"] == "n/a":
            continue
        st, vd = {}, {}
        for r in rows:
            st[r[f"{s}_status"]] = st.get(r[f"{s}_status"], 0) + 1
            vd[r[f"{s}_verdict"]] = vd.get(r[f"{s}_verdict"], 0) + 1
        print(f"\n  {LABELS[s]}: status {', '.join(f'{k} {v}' for k, v in sorted(st.items()))}; "
              f"verdict {', '.join(f'{k} {v}' for k, v in sorted(vd.items()))}")
        rel = [abs(float(r[f"{s}_rss_reported"]) - r[f"{s}_cost"]) / r[f"{s}_cost"] for r in rows
               if r[f"{s}_rss_reported"] != "" and np.isfinite(r[f"{s}_cost"]) and r[f"{s}_cost"] > 0]
        if rel:
            print(f"  (cost check: the harness's whitened cost vs mechcal's own rss at its solution, max "
                  f"relative difference {max(rel):.1e} over {len(rel)} fits)")
        errors = [r for r in rows if r[f"{s}_error"]]
        for r in errors[:5]:
            print(f"  raised on case {r['case']}: {r[f'{s}_error']}")
        if len(errors) > 5:
            print(f"  ... raised on {len(errors)} cases in all")
    above = sum(1 for r in rows if np.isfinite(r["cost_best"]) and r["cost_best"] > r["cost_truth"])
    within = sum(r["best_within_noise"] for r in rows)
    print(f"\n  best fit within noise (sqrt(best cost / dof) within the verdict's limit): "
          f"{within}/{len(rows)} "
          f"cases;\n  best cost above the cost at the true parameters on {above} "
          f"(there the free set fits worse than the truth)")


def _median(rows, s, key, conv_only, scale=1.0) -> str:
    v = [float(r[f"{s}_{key}"]) * scale for r in rows
         if r[f"{s}_{key}"] != "" and (not conv_only or int(r[f"{s}_converged"]))]
    return f"{np.median(v):.4g}" if v else "-"


def targets(rows):
    conv = {s: _count(rows, s)[0] for s in SOLVERS}
    n = len(rows)
    ok1 = conv["design"] >= conv["lm"]
    print()
    print(f"TARGET (i) mechcal initial=design converges on at least as many cases as scipy lm: "
          f"{conv['design']} vs {conv['lm']} of {n}: {'PASS' if ok1 else 'FAIL'}")
    better = max(conv["lm"], conv["trf"])
    if conv["auto"] is None:
        print(f"TARGET (ii) mechcal initial=auto converges on at least as many as the better of lm and trf "
              f"({better} of {n}): FAIL (n/a: this mechcal's calibrate has no 'initial' keyword)")
    else:
        print(f"TARGET (ii) mechcal initial=auto converges on at least as many as the better of lm and trf: "
              f"{conv['auto']} vs {better} of {n}: {'PASS' if conv['auto'] >= better else 'FAIL'}")
    bad_status = bad_verdict = raised = worst = worst_noise = missed = 0
    for r in rows:
        for s in MECHCAL:
            if r[f"{s}_converged"] == "n/a":
                continue
            any_converged = any(r[f"{t}_converged"] not in ("n/a", 0) for t in SOLVERS)
            if r[f"{s}_worst_poses"] and any_converged:
                worst += 1
                worst_noise += r["best_within_noise"]
            if int(r[f"{s}_converged"]):
                continue
            missed += 1
            if r[f"{s}_error"]:
                raised += 1
            elif r[f"{s}_success"]:
                bad_status += 1
            elif not r[f"{s}_says_not_converged"]:
                bad_verdict += 1
    ok3 = not (bad_status or bad_verdict or raised or worst)
    print(f"TARGET (iii) every non-converged mechcal fit says so (status and verdict), no verdict names "
          f"'{WORST}' on a case a solver converged on: {'PASS' if ok3 else 'FAIL'}: {missed} non-converged "
          f"mechcal fit(s): {bad_status} claim success, {bad_verdict} with a verdict that does not name the "
          f"stop, {raised} raised; {worst} verdict(s) name the worst poses ({worst_noise} of them where the "
          f"best fit is within noise)")
    return ok1, ok3


def write_csv(rows, path):
    keys = list(rows[0])
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp"
    with open(tmp, "w", newline="") as fh:
        fh.write("# bench_convergence: one row per case; lengths mm, angles deg, time s; costs are "
                 "whitened residual sums of squares (dimensionless)\n")
        w = csv.DictWriter(fh, keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)


def model_checks(indices, seed, rounds, offsets):
    """The hand-written arm model against mechcal on the first case of each family and measurement."""
    ok = True
    seen = set()
    for i in indices:
        combo = combo_of(i)
        if combo in seen:
            continue
        seen.add(combo)
        mech = mechanism(*combo)
        case = make_case(mech, *combo, i, seed, offsets)
        c = check_model(independent_model(mech), mech, mech.nominal, case.data.S, case.data.V, rounds=rounds,
                        label=f"{combo[0]} ({''.join(mech.joints)}) {combo[1]}, case {i}, at the nominal")
        ok &= c.ok
    return ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", type=int, default=300, help="number of cases (default 300)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the cases (default 1)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes over cases (default 1)")
    ap.add_argument("--quick", action="store_true", help="the first 20 cases (a smoke run)")
    ap.add_argument("--csv", default=None, help="write the per-case table to this CSV file")
    ap.add_argument("--step-control", choices=("lm", "dogleg"), default=None,
                    help="passed to mechcal.calibrate(step_control=...) (where it has the keyword)")
    ap.add_argument("--max-iterations", type=int, default=None,
                    help="mechcal's iteration limit (default: mechcal's own)")
    ap.add_argument("--free-set", choices=("design", "truth"), default="design",
                    help="the free set: identifiable at the design (default, as users have it) or at the "
                         "true parameters (a diagnostic: what a free set the truth supports does)")
    ap.add_argument("--offsets", choices=OFFSETS, default="magnitude",
                    help="base and tool offsets: uniform length/angle up to the limits (default), each "
                         "coordinate uniform within them (larger), or extreme (a base turned up to 180 deg, "
                         "joint offsets up to 0.3 rad: a stress test of the step control)")
    args = ap.parse_args(argv)
    if args.cases < 1 or args.jobs < 1:
        ap.error("--cases and --jobs must be >= 1")
    keywords = calibrate_keywords()
    if args.step_control and "step_control" not in keywords:
        print(f"bench_convergence: --step-control {args.step_control}: this mechcal's calibrate() has no "
              f"step_control keyword", file=sys.stderr)
        return 2
    n = 20 if args.quick else args.cases
    opts = {"has_initial": "initial" in keywords, "step_control": args.step_control,
            "max_iterations": args.max_iterations, "offsets": args.offsets, "free_set": args.free_set}
    print("bench_convergence: mechcal's solver from the design vs scipy least_squares, simulated serial arms")
    print(f"mechcal {mechcal.__version__} at {git_state(os.path.dirname(HERE))}; numpy {np.__version__}, "
          f"scipy {__import__('scipy').__version__}; BLAS threads: {blas_threads()}; {os.cpu_count()} CPUs, "
          f"{args.jobs} job(s)")
    start = "(keyword)" if opts["has_initial"] else "(no initial keyword: the default start)"
    print(f"{n} cases, seed {args.seed}, offsets {args.offsets}, free set identifiable at the "
          f"{args.free_set}; mechcal: initial=design {start}, "
          f"initial=auto "
          f"{'yes' if opts['has_initial'] else 'n/a'}, step_control {args.step_control or 'default'}, "
          f"max_iterations {args.max_iterations or 'default'}; scipy lm/trf: ftol=xtol=gtol={SCIPY_TOL:g}, "
          f"x_scale='jac', max_nfev={MAX_NFEV}, analytic Jacobian, from the design")
    if not model_checks(range(n), args.seed, 3 if args.quick else 5, args.offsets):
        print("the hand-written model disagrees with mechcal: stopping", file=sys.stderr)
        return 1
    jobs = [(i, args.seed, opts) for i in range(n)]
    t0 = time.perf_counter()
    rows = []
    if args.jobs > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(args.jobs) as pool:
            for row in pool.imap(run_case, jobs):
                rows.append(row)
                if len(rows) % 20 == 0:
                    sys.stderr.write(f"  {len(rows)}/{n} cases, {time.perf_counter() - t0:.0f} s\n")
    else:
        for job in jobs:
            rows.append(run_case(job))
            if len(rows) % 20 == 0:
                sys.stderr.write(f"  {len(rows)}/{n} cases, {time.perf_counter() - t0:.0f} s\n")
    print(f"({n} cases in {time.perf_counter() - t0:.0f} s)")
    if args.csv:
        write_csv(rows, args.csv)
        print(f"per-case table: {args.csv}")
    summary(rows)
    targets(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Measured effect of the weak-subspace stage, with a three-way protocol, over simulated machines.

For each machine (Trijoint 900H, default design, seeded manufacturing errors and
the suggested unmodelled errors: guide bow 8 um, waviness 1.5 um at 200 mm, a
drive error 1 um at 25 mm; docs/data.md) three data sets play three roles:

* calibration: the 99-pin plate, 2 um probing noise; fitted by plain
  Gauss-Newton, then by the modified calibration (k = 2, m_it = 3, objectives
  mean_abs + max_abs);
* selection: chooses the variant.  (a) straightness lines (3 horizontal +
  3 vertical, 40 points, 0.5 um noise: a laser straightness measurement), rule
  ``selection:straightness``; (b) a second grid (15 x 12, 2 um noise), rule
  ``selection:max_abs``;
* test (independent, only reported): the true positioning error of the
  calibrated model on a dense 30 x 25 grid over the plate and on 4 + 4 test
  lines at other positions than the selection lines, both simulated
  noise-free (measured minus computed is then the model's error, not noise).

Beside (a) and (b): (c) the calibration-norms-only rule (``knee`` for NSGA-II,
``weights`` for the GA), the rule an independent check found not to help, and
(d) the oracle among the returned variants: the one with the least held-out max
error on the test grid (not available in practice; shows what the search
returned), and (e) the oracle in the whole search box: a GA (same settings) on
the test grid's max error over the same weak subspace (shows what the subspace
holds, whether or not the calibration-set search finds it).  A set-based rule
keeps plain Gauss-Newton (``selected == -1``) where no variant beats it on the
selection set; that counts as "unchanged".

Reported per machine and rule: the change of held-out max error and of test
straightness against plain Gauss-Newton (um, negative = better); a summary per
rule: mean, min, max and how often it helps.

    python benchmarks/effect_study.py [--machines 12] [--first-seed 1] [--evaluations 2000]
        [--population 40] [--optimizer nsga2|weighted_sum_ga|both] [--markdown] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mechcal  # noqa: E402
from mechcal.core import units  # noqa: E402
from mechcal.plugins import objective_class  # noqa: E402
from mechcal.simulation import UnmodelledErrors, grid, lines, pin_plate  # noqa: E402

SIGMA_UM = 2.0          # probing noise of the pin plate and the second grid (1 sigma)
LINE_NOISE_UM = 0.5     # noise of the laser straightness measurement
RULES = ("lines", "grid2", "norms", "oracle", "box")
RULE_TEXT = {
    "lines": "selection:straightness on 3+3 lines",
    "grid2": "selection:max_abs on a 15x12 grid",
    "norms": "calibration norms only ({})",
    "oracle": "oracle: best returned variant (test grid)",
    "box": "oracle: best in the subspace box (search)",
}


def machine_sets(mech, machine_seed, unmodelled, quick=False):
    """The four data sets of one machine (mechanism units)."""
    um = units.factor("um", mech.length_unit)
    plate = mech.design.extras["pin_plate"]
    xr, yr = plate["x"], plate["y"]
    base = 1000 * int(machine_seed)

    def sim(targets, noise_um, k, line=None):
        return mechcal.simulate(mech, targets, noise=noise_um * um, machine_seed=machine_seed,
                                seed=base + k, unmodelled=unmodelled, line=line).data

    n_line = 20 if quick else 40
    sel_t, sel_l = lines(mech, 3, 3, n_line, xr, yr)          # lines at 1/6, 1/2, 5/6
    test_t, test_l = lines(mech, 4, 4, n_line, xr, yr)        # lines at 1/8, 3/8, 5/8, 7/8
    return {
        "calibration": sim(pin_plate(mech), SIGMA_UM, 1),
        "lines": sim(sel_t, LINE_NOISE_UM, 2, sel_l),
        "grid2": sim(grid(mech, (15, 12), xr, yr), SIGMA_UM, 3),
        "test_grid": sim(grid(mech, (15, 12) if quick else (30, 25), xr, yr), 0.0, 4),
        "test_lines": sim(test_t, 0.0, 5, test_l),
    }


class TestMetrics:
    """Held-out max error (test grid) and straightness (test lines) of parameter sets, in um."""

    def __init__(self, mech, test_grid, test_lines):
        self.mech, self.grid, self.lines = mech, test_grid, test_lines
        self.to_um = units.factor(mech.length_unit, "um")
        self.straightness = objective_class("straightness")().prepare(
            test_lines.V, test_lines.line, where="test lines")

    def __call__(self, D):
        D = np.atleast_2d(D)
        Eg, bad_g = self.mech.f_batch(D, self.grid.S, self.grid.V)
        El, bad_l = self.mech.f_batch(D, self.lines.S, self.lines.V)
        if np.any(bad_g) or np.any(bad_l):
            raise RuntimeError("a variant leaves the test poses' domain")
        return np.abs(Eg).max(axis=(1, 2)) * self.to_um, self.straightness(El) * self.to_um


def box_oracle(mech, cal, r, sigma, test, outcome, args, seed):
    """The least test-grid max error anywhere in the stage's search box (a GA on the test grid).

    The same weak subspace as ``modified_calibration`` builds (checked against
    its variants), searched directly on the test set's max error: what the
    subspace holds, not what the calibration-set norms can find.
    """
    from mechcal.core.parameters import sigma_in_mechanism_units
    from mechcal.core.problem import CalibrationProblem
    from mechcal.optimizers.builtin import WeightedSumGA
    from mechcal.stages.subspace import SearchProblem, SubspaceSpec, WeakSubspace

    problem = CalibrationProblem(mech, cal, r.free, sigma_in_mechanism_units(mech, sigma, cal))
    space = WeakSubspace(problem, r.d_nominal, SubspaceSpec(3, 2, "all", 3.0, None))
    D, _ = space.designs(outcome.X)
    if not (np.allclose(space.lower, outcome.lower) and np.allclose(space.upper, outcome.upper)
            and np.allclose(D, outcome.D, rtol=0, atol=1e-12)):
        raise RuntimeError("the rebuilt weak subspace differs from modified_calibration's")

    def evaluate(T):
        D, bad = space.designs(T)
        F = np.full(len(D), np.inf)
        ok = ~bad
        if ok.any():
            E, bad_t = mech.f_batch(D[ok], test.grid.S, test.grid.V)
            F[ok] = np.where(bad_t, np.inf, np.abs(E).max(axis=(1, 2)) * test.to_um)
        return F[:, None]

    search = SearchProblem(evaluate, space.lower, space.upper, ("test_max",), np.ones(1))
    res = WeightedSumGA(args.population, args.evaluations, seed).minimize(search)
    d, _ = space.designs(res.X[:1])
    return d[0]


_BOX_CACHE: dict = {}


def rank_correlation(a, b) -> float:
    """Spearman's rank correlation of two 1-D arrays (NaN with fewer than 3 values)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if len(a) < 3:
        return float("nan")
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def run_machine(mech, machine_seed, unmodelled, optimizer, args, sigma):
    sets = machine_sets(mech, machine_seed, unmodelled, args.quick)
    cal = sets["calibration"]
    r = mechcal.calibrate(mech, cal, sigma=sigma)
    test = TestMetrics(mech, sets["test_grid"], sets["test_lines"])
    gn_max, gn_str = (v[0] for v in test(r.d))
    common = dict(sigma=sigma, iterations=3, free_directions=2,
                  objectives=[("mean_abs", 1.0), ("max_abs", 1.0)], optimizer=optimizer,
                  evaluations=args.evaluations, population=args.population, seed=machine_seed,
                  validation=sets["test_grid"])
    norms_rule = "knee" if optimizer == "nsga2" else "weights"
    runs = {
        "lines": dict(select="selection:straightness", selection=sets["lines"]),
        "grid2": dict(select="selection:max_abs", selection=sets["grid2"]),
        "norms": dict(select=norms_rule),
    }
    row = {"seed": machine_seed, "gn_max": gn_max, "gn_str": gn_str}
    outcomes = {}
    for name, extra in runs.items():
        res = mechcal.modified_calibration(mech, cal, r, **common, **extra)
        o = res.subspace
        outcomes[name] = o
        mx, st = test(res.d)
        row[name] = (mx[0] - gn_max, st[0] - gn_str, o.selected)
    # The same seed gives the same search: every rule chose from the same variants.
    first = outcomes["lines"]
    for name, o in outcomes.items():
        if not (o.X.shape == first.X.shape and np.array_equal(o.X, first.X)):
            raise RuntimeError(f"machine {machine_seed}: the search of rule {name!r} differs "
                               f"from that of 'lines' (same seed)")
    # Cross-check: mechcal's own validation max_abs (the test grid) agrees with ours.
    j = first.objective_labels.index("max_abs")
    ours = test(first.D)[0]
    theirs = first.F["validation"][:, j] * test.to_um
    if not np.allclose(ours, theirs, rtol=0, atol=1e-6) or \
            abs(first.F_gauss_newton["validation"][j] * test.to_um - gn_max) > 1e-6:
        raise RuntimeError(f"machine {machine_seed}: validation max_abs disagrees with the test grid")
    mx, st = test(first.D)
    best = int(np.argmin(mx))
    row["oracle"] = (mx[best] - gn_max, st[best] - gn_str, best)
    if machine_seed not in _BOX_CACHE:        # independent of the optimizer: once per machine
        _BOX_CACHE[machine_seed] = box_oracle(mech, cal, r, sigma, test, first, args, machine_seed)
    bm, bs = test(_BOX_CACHE[machine_seed])
    row["box"] = (bm[0] - gn_max, bs[0] - gn_str, 0)
    row["n_variants"] = len(first.D)
    # How well does each criterion rank the returned variants like the test grid's max error?
    row["rho"] = {
        "lines": rank_correlation(first.F["selection"][:, first.objective_labels.index("straightness")], mx),
        "grid2": rank_correlation(outcomes["grid2"].F["selection"][:, j], mx),
        "cal max_abs": rank_correlation(first.F["calibration"][:, j], mx),
    }
    row["gn_cal_max"] = first.F_gauss_newton["calibration"][j] * test.to_um
    return row


def summarise(rows, rule):
    dm = np.array([r[rule][0] for r in rows])
    ds = np.array([r[rule][1] for r in rows])
    kept = np.array([r[rule][2] < 0 for r in rows])

    def counts(d):
        return (int(np.sum((d < 0) & ~kept)), int(np.sum((d > 0) & ~kept)),
                int(np.sum(kept | (d == 0))))

    return dm, ds, counts(dm), counts(ds)


def print_tables(rows, optimizer, markdown):
    norms_rule = "knee" if optimizer == "nsga2" else "weights"
    print(f"\n== optimizer {optimizer}: per machine (um; change against plain Gauss-Newton, "
          f"negative = better; [selected variant, -1 = Gauss-Newton kept]) ==")
    head = f"{'seed':>4} {'var':>3} {'GN cal':>6} {'GN max':>6} {'GN str':>6} |"
    head += "".join(f" {r + ' dmax':>11} {'dstr':>6} {'[sel]':>5} |" for r in RULES)
    print(head)
    for row in rows:
        line = (f"{row['seed']:>4} {row['n_variants']:>3} {row['gn_cal_max']:6.2f} "
                f"{row['gn_max']:6.2f} {row['gn_str']:6.2f} |")
        for r in RULES:
            dm, ds, sel = row[r]
            line += f" {dm:+11.2f} {ds:+6.2f} {'-' if r == 'box' else sel:>5} |"
        print(line)
    gn_max = np.array([r["gn_max"] for r in rows])
    gn_str = np.array([r["gn_str"] for r in rows])
    print(f"plain Gauss-Newton over {len(rows)} machines: held-out max {gn_max.min():.2f}-"
          f"{gn_max.max():.2f} um (mean {gn_max.mean():.2f}), test straightness "
          f"{gn_str.min():.2f}-{gn_str.max():.2f} um (mean {gn_str.mean():.2f})")

    print(f"\n== optimizer {optimizer}: summary over {len(rows)} machines (um; change against "
          f"plain Gauss-Newton; better/worse/unchanged) ==")
    print(f"{'rule':<42} {'held-out max: mean':>18} {'min':>6} {'max':>6} {'b/w/u':>8} | "
          f"{'straightness: mean':>18} {'min':>6} {'max':>6} {'b/w/u':>8}")
    md = ["| selection rule | held-out max: mean | min | max | better / worse / unchanged "
          "| straightness: mean | min | max | better / worse / unchanged |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in RULES:
        dm, ds, cm, cs = summarise(rows, r)
        text = RULE_TEXT[r].format(norms_rule)
        print(f"{text:<42} {dm.mean():+18.2f} {dm.min():+6.2f} {dm.max():+6.2f} "
              f"{'/'.join(map(str, cm)):>8} | {ds.mean():+18.2f} {ds.min():+6.2f} {ds.max():+6.2f} "
              f"{'/'.join(map(str, cs)):>8}")
        md.append(f"| {text} | {dm.mean():+.2f} | {dm.min():+.2f} | {dm.max():+.2f} | "
                  f"{' / '.join(map(str, cm))} | {ds.mean():+.2f} | {ds.min():+.2f} | "
                  f"{ds.max():+.2f} | {' / '.join(map(str, cs))} |")
    if rows[0]["n_variants"] >= 3:
        parts = []
        for k in rows[0]["rho"]:
            v = np.array([r["rho"][k] for r in rows])
            parts.append(f"{k} median {np.median(v):+.2f} (min {v.min():+.2f}, max {v.max():+.2f})")
        print("rank correlation over the returned variants with the held-out max: " + "; ".join(parts))
    if markdown:
        print(f"\nMarkdown ({optimizer}):\n")
        print("\n".join(md))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machines", type=int, default=12, help="number of machine seeds (default 12)")
    ap.add_argument("--first-seed", type=int, default=1, help="first machine seed (default 1)")
    ap.add_argument("--evaluations", type=int, default=2000)
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--optimizer", choices=("nsga2", "weighted_sum_ga", "both"), default="nsga2",
                    help="nsga2 (default: the Pareto set gives selection a choice), "
                         "weighted_sum_ga (one variant), or both")
    ap.add_argument("--markdown", action="store_true", help="also print the summary as markdown")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: 2 machines, 400 evaluations, population 20, smaller test sets")
    args = ap.parse_args(argv)
    if args.quick:
        args.machines, args.evaluations, args.population = 2, 400, 20
    if args.machines < 1:
        ap.error("--machines must be >= 1")

    mech = mechcal.load_mechanism("trijoint_900h")
    unmodelled = UnmodelledErrors.suggested(mech.length_unit)
    sigma_mm = SIGMA_UM * units.factor("um", mech.length_unit)
    sigma = {name: sigma_mm for name in mech.output_names}
    seeds = list(range(args.first_seed, args.first_seed + args.machines))
    optimizers = ("nsga2", "weighted_sum_ga") if args.optimizer == "both" else (args.optimizer,)
    print(f"effect_study: trijoint_900h (default design), machine seeds {seeds[0]}-{seeds[-1]}, "
          f"unmodelled {unmodelled.as_dict()} ({mech.length_unit}), probing noise {SIGMA_UM} um, "
          f"line noise {LINE_NOISE_UM} um; k=2, m_it=3, objectives mean_abs+max_abs, "
          f"{args.evaluations} evaluations, population {args.population}, "
          f"optimizer {', '.join(optimizers)}{' (quick)' if args.quick else ''}")
    for optimizer in optimizers:
        t0 = time.perf_counter()
        rows = [run_machine(mech, s, unmodelled, optimizer, args, sigma) for s in seeds]
        print_tables(rows, optimizer, args.markdown)
        print(f"({optimizer}: {time.perf_counter() - t0:.1f} s for {len(seeds)} machines x "
              f"3 modified calibrations{' + the box search' if optimizer == optimizers[0] else ''})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

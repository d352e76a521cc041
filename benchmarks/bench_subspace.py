"""Speed of the weak-subspace stage: the paper's configuration on the 99-pin example.

k = 2 free directions, m_it = 3 iterations (6 variables), 2000 evaluations of the
weighted-sum GA.  The paper: "a few minutes on a PC"; the aim here: <= 1 s.
The baseline in the same run is a naive loop that evaluates the same objectives
one individual at a time (a population of one per call).

    python benchmarks/bench_subspace.py [--repeat 5] [--evaluations 2000] [--population 40]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mechcal  # noqa: E402
from mechcal.core.problem import CalibrationProblem  # noqa: E402
from mechcal.objectives.builtin import MaxAbs, MeanAbs  # noqa: E402
from mechcal.optimizers.builtin import WeightedSumGA  # noqa: E402
from mechcal.simulation import pin_plate  # noqa: E402
from mechcal.stages.subspace import (  # noqa: E402  # noqa: E402
    ObjectiveTerm,
    SearchProblem,  # noqa: E402
    SubspaceSpec,
    WeakSubspace,
    optimize_subspace,
)


class _Naive(WeightedSumGA):
    """The same GA, but its problem evaluates one individual per call."""

    def _minimize(self, problem):
        one = problem.evaluate

        def loop(X):
            return np.vstack([one(x[None, :]) for x in X])

        return super()._minimize(SearchProblem(loop, problem.lower, problem.upper,
                                               problem.objective_names, problem.weights))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--evaluations", type=int, default=2000)
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)

    mech = mechcal.load_mechanism("trijoint_900h")
    sim = mechcal.simulate(mech, pin_plate(mech), noise=0.002, machine_seed=1, seed=2)
    result = mechcal.calibrate(mech, sim.data)
    problem = CalibrationProblem(mech, sim.data, result.free)
    space = WeakSubspace(problem, result.d_nominal, SubspaceSpec(iterations=3, free_directions=2))
    terms = [ObjectiveTerm(MeanAbs(), 1.0), ObjectiveTerm(MaxAbs(), 1.0)]
    print(f"bench_subspace: trijoint_900h, 99 pins, k=2, m_it=3 ({space.n_var} variables), "
          f"{args.evaluations} evaluations, population {args.population}, repeat {args.repeat}")

    def run(cls):
        t = time.perf_counter()
        out = optimize_subspace(space, terms, cls(args.population, args.evaluations, args.seed),
                                result.d)
        return time.perf_counter() - t, out

    fast, naive = [], []
    run(WeightedSumGA)                                    # warm-up (imports, caches)
    for _ in range(args.repeat):                          # interleaved: same noise for both
        fast.append(run(WeightedSumGA))
        naive.append(run(_Naive))
    tf = statistics.median(t for t, _ in fast)
    tn = statistics.median(t for t, _ in naive)
    best_f = fast[0][1].F["calibration"][0] @ np.ones(2)
    best_n = naive[0][1].F["calibration"][0] @ np.ones(2)
    n_eval = int(fast[0][1].best_history[-1, 0])
    print(f"  vectorised (a population per call): median {tf:.3f} s, {n_eval / tf:,.0f} evaluations/s, "
          f"best weighted sum {best_f * 1000:.4f} um")
    print(f"  naive (one individual per call):    median {tn:.3f} s, {n_eval / tn:,.0f} evaluations/s, "
          f"best weighted sum {best_n * 1000:.4f} um")
    print(f"  same result: {np.array_equal(fast[0][1].X, naive[0][1].X)}")
    print(f"  ratio vectorised / naive = {tf / tn:.3f}")
    print(f"HEADLINE: {args.evaluations} evaluations in {tf:.3f} s (aim <= 1 s: "
          f"{'yes' if tf <= 1.0 else 'no'}); {tn / tf:.1f}x faster than the per-individual loop")


if __name__ == "__main__":
    main()

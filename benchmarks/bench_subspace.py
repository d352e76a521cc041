"""Speed of the weak-subspace stage: the paper's configuration on the 99-pin example.

k = 2 free directions, m_it = 3 iterations (6 variables), 2000 evaluations of the
weighted-sum GA.  The paper: "a few minutes on a PC"; the aim here: <= 1 s.
The baseline in the same run is a naive loop that evaluates the same objectives
one individual at a time (a population of one per call).

``--example``: the stage alone (``SubspaceStage.run``) of the bundled
``examples/trijoint_900h/pipeline_subspace.yaml`` (or ``--pipeline PATH``), its
calibration stage run once, untimed, through the pipeline API; the aim: <= 0.3 s.
``--profile N``: also print the N top lines (cumulative time) of a cProfile of one run.

    python benchmarks/bench_subspace.py [--repeat 5] [--evaluations 2000] [--population 40]
    python benchmarks/bench_subspace.py --example [--repeat 7] [--profile 25]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import blas_threads, git_state  # noqa: E402

import mechcal  # noqa: E402
from mechcal.core.problem import CalibrationProblem  # noqa: E402
from mechcal.objectives.builtin import MaxAbs, MeanAbs  # noqa: E402
from mechcal.optimizers.builtin import WeightedSumGA  # noqa: E402
from mechcal.simulation import pin_plate  # noqa: E402
from mechcal.stages.subspace import (  # noqa: E402
    ObjectiveTerm,
    SearchProblem,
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


ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "trijoint_900h" / "pipeline_subspace.yaml"
EXAMPLE_AIM = 0.3


def _profile(fn, top):
    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("cumulative").print_stats(top)
    print(out.getvalue().rstrip())


def example(args):
    """Time ``SubspaceStage.run`` alone on a pipeline whose calibration stage ran once."""
    from mechcal._threads import limited
    from mechcal.pipeline.run import prepare
    from mechcal.stages.subspace.stage import SubspaceStage

    prep = prepare(args.pipeline)
    stages = [s for s in prep.stages if isinstance(s, SubspaceStage)]
    if len(stages) != 1:
        raise SystemExit(f"{args.pipeline}: expected one subspace stage, found {len(stages)}")
    sub = stages[0]
    run = prep.run
    for stage in prep.stages[:prep.stages.index(sub)]:     # the calibration, untimed
        run.result = stage.run(run)
    before = run.result
    opt = sub.settings.optimizer
    print(f"bench_subspace --example: {args.pipeline.name}, {opt.name}, {opt.evaluations} evaluations, "
          f"population {opt.population}, repeat {args.repeat}; {git_state(str(ROOT))}, {blas_threads()}")

    def once():
        run.result = before
        t, c = time.perf_counter(), time.process_time()
        with limited():                                    # as the command line runs it
            out = sub.run(run)
        return time.perf_counter() - t, time.process_time() - c, out

    *_, first = once()                                     # warm-up (imports, compiled code)
    times, cpu = [], []
    for _ in range(args.repeat):
        t, c, out = once()
        times.append(t)
        cpu.append(c)
        same = np.array_equal(out.d, first.d) and np.array_equal(
            out.stages["subspace"].best_history, first.stages["subspace"].best_history)
        if not same:
            raise SystemExit("the stage's result changed between repetitions")
    o = first.stages["subspace"]
    med, best = statistics.median(times), min(times)
    print(f"  SubspaceStage.run: median {med:.3f} s, min {best:.3f} s over {args.repeat} "
          f"({', '.join(f'{t:.3f}' for t in times)}); CPU time median {statistics.median(cpu):.3f} s, "
          f"min {min(cpu):.3f} s; {int(o.best_history[-1, 0])} evaluations, "
          f"best weighted sum {o.best_history[-1, 1] * 1000:.6f} um, selected variant {o.selected}")
    if args.profile:
        _profile(once, args.profile)
    print(f"HEADLINE: the subspace stage of {args.pipeline.name}: median {med:.3f} s (min {best:.3f} s) "
          f"for {int(o.best_history[-1, 0])} evaluations (aim <= {EXAMPLE_AIM} s: "
          f"{'yes' if med <= EXAMPLE_AIM else 'no'})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--evaluations", type=int, default=2000)
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--example", action="store_true",
                    help="time the subspace stage alone of the bundled pipeline (or --pipeline)")
    ap.add_argument("--pipeline", type=Path, default=EXAMPLE, help="the pipeline of --example")
    ap.add_argument("--profile", type=int, default=0, metavar="N",
                    help="--example: print the N top lines of a cProfile of one run")
    args = ap.parse_args(argv)
    if args.example:
        return example(args)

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

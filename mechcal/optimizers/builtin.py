"""mechcal's own optimizers, on pymoo: a real-coded GA on the weighted sum, and NSGA-II."""

from __future__ import annotations

import numbers

import numpy as np

from ..errors import UserError
from ..hookspecs import hookimpl
from ..stages.subspace.optimizer import OptimizationResult, Optimizer, SearchProblem

#: Options of both built-in optimizers (None: pymoo's default of the algorithm).
OPERATOR_OPTIONS = {"crossover_eta": None, "crossover_prob": None, "mutation_eta": None}


def _pymoo_problem(problem: SearchProblem, weighted: bool, history: list):
    """A pymoo Problem evaluated a whole population per call (never per individual)."""
    from pymoo.core.problem import Problem

    n_obj = 1 if weighted else len(problem.objective_names)
    counter = {"n": 0, "best": np.inf}

    class _Search(Problem):
        def __init__(self):
            super().__init__(n_var=problem.n_var, n_obj=n_obj, xl=problem.lower, xu=problem.upper)

        def _evaluate(self, X, out, *args, **kwargs):
            F = problem.evaluate(X)
            ws = F @ problem.weights
            counter["n"] += len(X)
            counter["best"] = min(counter["best"], float(ws.min()))
            history.append((counter["n"], counter["best"]))
            if problem.progress is not None:
                problem.progress(counter["n"])
            out["F"] = ws[:, None] if weighted else F

    return _Search()


def _run(algorithm, problem: SearchProblem, weighted: bool, evaluations: int, seed: int):
    from pymoo.optimize import minimize

    history: list = []
    res = minimize(_pymoo_problem(problem, weighted, history), algorithm, ("n_eval", evaluations),
                   seed=seed, verbose=False, save_history=False)
    return res, np.array(history, dtype=float).reshape(-1, 2)


class _PymooOptimizer(Optimizer):
    """Options of pymoo's SBX crossover and polynomial mutation (None: the algorithm's default)."""

    options = OPERATOR_OPTIONS

    def _check_settings(self) -> None:
        for key, low, high in (("crossover_eta", 0.0, 1e6), ("crossover_prob", 0.0, 1.0),
                               ("mutation_eta", 0.0, 1e6)):
            v = self.settings[key]
            if v is not None and (isinstance(v, bool) or not isinstance(v, numbers.Real)
                                  or not low <= v <= high):
                raise UserError(f"optimizer {self.name!r}: option {key!r} must be a number in "
                                f"[{low:g}, {high:g}], got {v!r}")

    def _operators(self) -> dict:
        """The crossover and mutation to pass to the pymoo algorithm, where options change them."""
        from pymoo.operators.crossover.sbx import SBX
        from pymoo.operators.mutation.pm import PM

        s = self.settings
        out = {}
        if s["crossover_eta"] is not None or s["crossover_prob"] is not None:
            kw = {k: s[f"crossover_{k}"] for k in ("eta", "prob") if s[f"crossover_{k}"] is not None}
            out["crossover"] = SBX(**{"eta": 15, "prob": 0.9, **kw})
        if s["mutation_eta"] is not None:
            out["mutation"] = PM(eta=s["mutation_eta"])
        return out


class WeightedSumGA(_PymooOptimizer):
    """Real-coded genetic algorithm (SBX crossover, polynomial mutation) on the weighted sum."""

    name = "weighted_sum_ga"
    description = "real-coded GA (pymoo) on the weighted sum of the objectives: one best variant"
    multi_objective = False

    def _minimize(self, problem: SearchProblem) -> OptimizationResult:
        from pymoo.algorithms.soo.nonconvex.ga import GA

        res, hist = _run(GA(pop_size=self.population, eliminate_duplicates=True, **self._operators()),
                         problem, True, self.evaluations, self.seed)
        X = np.atleast_2d(res.X).astype(float)
        return OptimizationResult(X, problem.evaluate(X), hist, int(hist[-1, 0]),
                                  f"GA: {int(hist[-1, 0])} evaluations, population {self.population}")


class NSGA2(_PymooOptimizer):
    """NSGA-II: the Pareto set of the objectives."""

    name = "nsga2"
    description = "NSGA-II (pymoo): the Pareto set of the objectives as variants"
    multi_objective = True

    def _minimize(self, problem: SearchProblem) -> OptimizationResult:
        from pymoo.algorithms.moo.nsga2 import NSGA2 as _NSGA2

        res, hist = _run(_NSGA2(pop_size=self.population, **self._operators()), problem, False,
                         self.evaluations, self.seed)
        X = np.atleast_2d(res.X).astype(float)
        F = np.atleast_2d(res.F).astype(float)
        order = np.lexsort(F.T[::-1])           # variants sorted by the first objective
        X, F = X[order], F[order]
        keep = np.unique(np.round(F, 12), axis=0, return_index=True)[1]
        keep.sort()
        return OptimizationResult(X[keep], F[keep], hist, int(hist[-1, 0]),
                                  f"NSGA-II: {int(hist[-1, 0])} evaluations, population "
                                  f"{self.population}, {len(keep)} Pareto variants")


@hookimpl
def mechcal_register(registry):
    registry.add_optimizer(WeightedSumGA)
    registry.add_optimizer(NSGA2)

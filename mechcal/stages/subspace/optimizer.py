"""The optimizer contract: minimise a search problem evaluated a population at a time."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

from ...errors import UserError


@dataclass(frozen=True)
class SearchProblem:
    """What an optimizer minimises.

    Attributes
    ----------
    evaluate : callable
        ``X (P, n_var) -> F (P, n_obj)``: all objectives of a whole population.
    lower, upper : ndarray (n_var,)
        Bounds of the variables.
    objective_names : tuple of str
    weights : ndarray (n_obj,)
        Weights of the objectives for a weighted sum (single-objective optimizers).
    progress : callable, optional
        ``progress(n_evaluations)`` after each population (e.g. a progress bar).
    """

    evaluate: Callable
    lower: np.ndarray
    upper: np.ndarray
    objective_names: tuple
    weights: np.ndarray
    progress: Callable | None = None

    @property
    def n_var(self) -> int:
        return len(self.lower)


@dataclass(frozen=True)
class OptimizationResult:
    """What an optimizer returns.

    Attributes
    ----------
    X : ndarray (V, n_var)
        The variants: the best point (single objective) or the Pareto set.
    F : ndarray (V, n_obj)
        All objectives of each variant.
    best_history : ndarray (E, 2)
        ``(evaluations so far, best weighted-sum objective so far)`` after each population.
    n_evaluations : int
    message : str
    """

    X: np.ndarray
    F: np.ndarray
    best_history: np.ndarray
    n_evaluations: int
    message: str


#: Defaults of every optimizer's budget (the pipeline's ``optimizer:`` block uses them too).
DEFAULT_POPULATION = 40
DEFAULT_EVALUATIONS = 2000
DEFAULT_SEED = 0


class Optimizer(ABC):
    """Abstract optimizer.

    Class attributes
    ----------------
    name, description : str
    multi_objective : bool
        True if it returns a Pareto set, False if the best weighted sum.
    options : dict
        Option name -> default value accepted by the constructor besides
        ``population``, ``evaluations`` and ``seed`` (``optimizer.options`` in
        a pipeline).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    multi_objective: ClassVar[bool] = False
    options: ClassVar[dict] = {}
    #: Largest evaluation budget (a bound on what a pipeline can make us compute).
    MAX_EVALUATIONS: ClassVar[int] = 10_000_000

    def __init__(self, population: int = DEFAULT_POPULATION, evaluations: int = DEFAULT_EVALUATIONS,
                 seed: int = DEFAULT_SEED, **options):
        for label, v, low in (("population", population, 2), ("evaluations", evaluations, 1)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise UserError(f"optimizer {self.name!r}: {label} must be an integer >= {low}, got {v!r}")
        if evaluations > self.MAX_EVALUATIONS:
            raise UserError(f"optimizer {self.name!r}: evaluations must be at most "
                            f"{self.MAX_EVALUATIONS}, got {evaluations!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise UserError(f"optimizer {self.name!r}: seed must be an integer >= 0, got {seed!r}")
        unknown = [k for k in options if k not in self.options]
        if unknown:
            known = ", ".join(self.options) or "none"
            raise UserError(f"optimizer {self.name!r}: unknown option {unknown[0]!r} (options: {known})")
        self.population = int(population)
        self.evaluations = int(evaluations)
        self.seed = int(seed)
        self.settings = {**self.options, **options}
        self._check_settings()

    def _check_settings(self) -> None:  # noqa: B027  (a hook with nothing to check by default)
        """Validate ``self.settings`` (raise UserError); override where there are options."""

    def minimize(self, problem: SearchProblem) -> OptimizationResult:
        """Minimise ``problem``; check the result's shapes."""
        res = self._minimize(problem)
        if res.X.ndim != 2 or res.X.shape[1] != problem.n_var or res.F.shape != (
                len(res.X), len(problem.objective_names)):
            raise ValueError(f"optimizer {self.name!r} returned X {res.X.shape}, F {res.F.shape}")
        return res

    @abstractmethod
    def _minimize(self, problem: SearchProblem) -> OptimizationResult: ...

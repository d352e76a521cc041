"""The optimizer contract: minimise a search problem evaluated a population at a time."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

from ..errors import UserError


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


class Optimizer(ABC):
    """Abstract optimizer.

    Class attributes
    ----------------
    name, description : str
    multi_objective : bool
        True if it returns a Pareto set, False if the best weighted sum.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    multi_objective: ClassVar[bool] = False

    def __init__(self, population: int = 40, evaluations: int = 2000, seed: int = 0):
        for label, v, low in (("population", population, 2), ("evaluations", evaluations, 1)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise UserError(f"optimizer {self.name!r}: {label} must be an integer >= {low}, got {v!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise UserError(f"optimizer {self.name!r}: seed must be an integer, got {seed!r}")
        self.population = int(population)
        self.evaluations = int(evaluations)
        self.seed = int(seed)

    def minimize(self, problem: SearchProblem) -> OptimizationResult:
        """Minimise ``problem``; check the result's shapes."""
        res = self._minimize(problem)
        if res.X.ndim != 2 or res.X.shape[1] != problem.n_var or res.F.shape != (
                len(res.X), len(problem.objective_names)):
            raise ValueError(f"optimizer {self.name!r} returned X {res.X.shape}, F {res.F.shape}")
        return res

    @abstractmethod
    def _minimize(self, problem: SearchProblem) -> OptimizationResult: ...

"""The weak-subspace stage: everything it owns in one package.

* :mod:`.parametrisation`: the weak components of the Newton steps as free
  variables, for a whole population at once (:class:`WeakSubspace`);
* :mod:`.objective`, :mod:`.optimizer`: the contracts of error norms and
  optimizers (plugins implement them; the built-ins are in
  :mod:`mechcal.objectives.builtin` and :mod:`mechcal.optimizers.builtin`);
* :mod:`.search`: the search and the choice of a variant;
* :mod:`.settings`: the ``subspace:`` block of a pipeline;
* :mod:`.stage`: the stage (checks, run, dataset and report parts).
"""

from .objective import Objective
from .optimizer import OptimizationResult, Optimizer, SearchProblem
from .parametrisation import SubspaceSpec, WeakSubspace
from .search import ObjectiveTerm, SubspaceOutcome, optimize_subspace, parse_rule
from .settings import ObjectiveSpec, OptimizerSpec, SubspaceSettings
from .stage import SubspaceStage, run_modified

__all__ = ["Objective", "Optimizer", "SearchProblem", "OptimizationResult", "SubspaceSpec", "WeakSubspace",
           "ObjectiveTerm", "SubspaceOutcome", "optimize_subspace", "parse_rule", "SubspaceSettings",
           "ObjectiveSpec", "OptimizerSpec", "SubspaceStage", "run_modified"]

"""Everything a plugin author needs, in one namespace.

A mechanism plugin::

    from mechcal.plugin import Mechanism, hookimpl, load_design

    class Slider(Mechanism):
        name = "slider"
        description = "a carriage on a tilted guide"
        parameters = {"x0": "length", "y0": "length", "phi": "angle"}
        inputs = {"s": "length"}
        outputs = {"x": "length", "y": "length"}

        @classmethod
        def default_design(cls):
            return load_design({"nominal": {"x0": 0.0, "y0": 0.0, "phi": 0.1}}, cls)

        def evaluate(self, d, S, V):
            ...                                  # f, df/dd, df/dS, df/dV

    @hookimpl
    def mechcal_register(registry):
        registry.add_mechanism(Slider)

and the entry point ``[project.entry-points.mechcal] slider = "my_package.plugin"``.
docs/plugins.md walks through a complete plugin package.
"""

from __future__ import annotations

from .core.design import Design
from .core.mechanism import Mechanism
from .core.names import QUANTITY_KINDS, RESERVED
from .core.targets import grid, lines, pin_plate, random_targets
from .errors import DomainError, UserError, describe_rows
from .hookspecs import hookimpl
from .io.designs import FiniteFloat, Range, load_design, options_of, packaged_design
from .io.models import Model
from .mechanisms.symbolic import SymbolicMechanism
from .plugins import Registrar, check_shapes
from .stages.base import DatasetPart, Run, Stage
from .stages.subspace.objective import Objective
from .stages.subspace.optimizer import OptimizationResult, Optimizer, SearchProblem
from .stages.table import Column, Table
from .testing import jacobian_errors

__all__ = [
    "hookimpl", "Registrar",
    "Mechanism", "SymbolicMechanism", "Design", "load_design", "packaged_design", "options_of", "Model",
    "FiniteFloat", "Range", "QUANTITY_KINDS", "RESERVED",
    "Objective", "Optimizer", "SearchProblem", "OptimizationResult",
    "Stage", "Run", "DatasetPart", "Table", "Column",
    "UserError", "DomainError", "describe_rows",
    "grid", "lines", "pin_plate", "random_targets",
    "check_shapes", "jacobian_errors",
]

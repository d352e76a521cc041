"""The stage protocol: what every step of a pipeline provides.

A pipeline is a sequence of stages.  The calibration (:mod:`mechcal.stages.calibration`)
always runs first; every other stage has its own block in the pipeline file,
keyed by the stage's ``name`` and described by its ``settings_model``, and
runs when the block is there.  A stage provides five things:

``check(run)``
    Everything that can be checked before anything runs (``mechcal validate``
    stops after the checks of every stage): raise a
    :class:`~mechcal.errors.UserError` naming the file and key.
``run(run)``
    Do the work on ``run.result`` (the result so far) and return the new
    result, with the stage's outcome in ``result.stages[name]``.
``dataset_part(outcome, result)``
    The variables, coordinates and attributes the stage adds to results.nc
    (documented in docs/results.md: a public contract).
``report_section(outcome, result)``
    Its part of the report: lines (``str``) and tables
    (:class:`mechcal.stages.table.Table`), which the text report prints and
    ``report.html`` renders as HTML tables.
``figures(outcome, result)``
    Its figures for report.html, under its ``title``.

and declares what it cannot run with (``conflicts``: other stages' names), the
calibration losses it supports (``losses``) and what it needs of the data and
the mechanism (``requires``: names of :data:`REQUIREMENTS`); the declarations
of every configured stage are checked once, before any stage's own ``check``
(:func:`check_declarations`), for ``mechcal validate`` and ``run`` alike.

Adding a stage is one new module with a :class:`Stage` subclass and its
registration (``registry.add_stage(cls)`` in a ``mechcal_register`` hook):
docs/architecture.md shows it with the weak-subspace stage.
"""

from __future__ import annotations

import sys
from abc import ABC, abstractmethod
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, ClassVar


@dataclass
class DatasetPart:
    """What a stage adds to the results dataset: ``(dims, values, attrs)`` per variable."""

    coords: dict = field(default_factory=dict)
    data_vars: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)


@dataclass
class Run:
    """Everything the stages of one pipeline run share.

    Attributes
    ----------
    pipeline : object
        The validated pipeline (a settings model).
    source : str
        The pipeline file (``"<pipeline>"`` for a mapping), for messages.
    mechanism : Mechanism
    data : dict
        The data sets by role: ``calibration`` and, where given, ``selection``,
        ``validation`` (:class:`~mechcal.core.data.Measurements`).
    registry : Registry
        The plugins (objective, optimizer and stage classes by name).
    provenance : dict
        Hashes and sources recorded in the results.
    quiet : bool
        No progress bars or report.
    result : Result or None
        The result so far (None before the calibration).
    calibration : CalibrationOutcome or None
        What the calibration stage found (its result, the resolved free set,
        sigma, the solver options and the start): what later stages read.
    """

    pipeline: Any
    source: str
    mechanism: Any
    data: dict
    registry: Any
    provenance: dict = field(default_factory=dict)
    quiet: bool = True
    result: Any = None
    document: Any = None
    calibration: Any = None

    def key(self, *parts) -> str:
        """``"pipeline.yaml: subspace"``: where a stage's messages point."""
        return ": ".join([self.source, ".".join(str(p) for p in parts)]) if parts else self.source

    def locate(self, exc, prefix: str | None = None):
        """A stage's :class:`~mechcal.errors.UserError` placed in the pipeline file.

        Its key goes below ``prefix`` (the stage's block), and the file and the
        line of that key are filled in; an error that names its own file
        (a data file) is returned as it is.
        """
        if exc.where:
            return exc
        exc = exc.under(prefix) if prefix else exc
        path = [int(p) if p.isdigit() else p for p in (exc.key or "").split(".") if p]
        line = None
        if self.document is not None and path:
            while path and line is None:        # the deepest key the file has
                line = self.document.line(path)
                path = path[:-1]
        return exc.located(self.source, line)

    @contextmanager
    def progress(self, total: int, desc: str, unit: str = "it"):
        """A progress bar on stderr (none when quiet or without a terminal); yields ``update(n)``."""
        from tqdm import tqdm

        bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                   disable=self.quiet or not sys.stderr.isatty())
        done = [0]

        def update(n):
            n = min(int(n), total)
            bar.update(n - done[0])
            done[0] = n

        try:
            yield update
        finally:
            bar.close()


class Stage(ABC):
    """A step of a pipeline (see the module docstring for the protocol).

    Class attributes
    ----------------
    name : str
        The key of the stage's block in a pipeline file, e.g. ``"subspace"``.
    description : str
        One line for ``mechcal plugins``.
    settings_model : type
        The pydantic model of the block (a :class:`mechcal.io.models.Model`).
    order : int
        Where the stage runs among the stages of a pipeline (lower first).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    settings_model: ClassVar[Any] = None
    order: ClassVar[int] = 100
    #: The heading of the stage's part of report.html (default: its name).
    title: ClassVar[str] = ""
    #: Stages this one cannot run with in one pipeline (by name).
    conflicts: ClassVar[tuple] = ()
    #: The calibration's losses (``solver.loss``) the stage supports; None: every one.
    losses: ClassVar[tuple | None] = None
    #: What the stage needs of the data and the mechanism (names of :data:`REQUIREMENTS`).
    requires: ClassVar[tuple] = ()

    def __init__(self, settings):
        self.settings = settings

    @classmethod
    def declared(cls) -> dict:
        """What the stage declares (``mechcal plugins`` lists it)."""
        return {"conflicts": tuple(cls.conflicts), "losses": cls.losses, "requires": tuple(cls.requires)}

    @classmethod
    def configured(cls, pipeline):
        """The stage's settings in ``pipeline``, or None if the pipeline does not run it."""
        return getattr(pipeline, cls.name, None)

    def check(self, run: Run) -> None:  # noqa: B027 - a stage may have nothing to check
        """Check everything possible before anything runs (raise UserError)."""

    @abstractmethod
    def run(self, run: Run):
        """Run the stage on ``run.result``; return the new result."""

    @classmethod
    def dataset_part(cls, outcome, result) -> DatasetPart:
        """What the stage adds to results.nc."""
        return DatasetPart()

    @classmethod
    def report_section(cls, outcome, result) -> list:
        """The stage's part of the report: lines (str) and tables (:class:`~mechcal.stages.table.Table`)."""
        return []

    @classmethod
    def figures(cls, outcome, result) -> list:
        """The stage's figures for report.html: ``[(name, caption, make)]``, ``make()`` giving a
        matplotlib Figure or None (nothing to show); drawn with :mod:`mechcal.stages.figure_kit`."""
        return []


def lost_cells(mechanism, data) -> str | None:
    """``data``'s lost marker readings (empty cells of outputs it measures), in words, naming the
    first file that has them and its poses; None: none."""
    import numpy as np

    from ..core.data import marker_groups, missing_outputs
    from ..errors import describe_rows

    miss = missing_outputs(mechanism, data)
    if miss is None:
        return None
    for b in data.parts:
        lost = miss[b.start:b.stop]
        rows = np.flatnonzero(lost.any(axis=1))
        if rows.size:
            # A reading is a marker at a pose: an empty cell drops its whole marker there.
            readings = sum(int(lost[:, list(g)].any(axis=1).sum()) for g in marker_groups(mechanism))
            return (f"{readings} lost marker reading(s) (empty cells) in {rows.size} pose(s) of {b.source}: "
                    f"poses {describe_rows(data.pose[rows + b.start])}")
    return None


def _measured_outputs(run) -> str | None:
    data = run.data["calibration"]
    if data.self_calibration:
        return "every output measured (these data have unmeasured outputs: self-calibration)"
    for ds in run.data.values():
        lost = None if ds is None else lost_cells(run.mechanism, ds)
        if lost:
            return f"every output measured in every pose ({lost})"
    return None


def _explicit_weights(run) -> str | None:
    weights = run.pipeline.weights          # the calibration's block, declared by the pipeline model
    sigma = (weights.sigma if weights is not None else None) or {}
    mech = run.mechanism
    if not mech.explicit:
        return (f"an explicit mechanism (f = measured - computed outputs); {mech.name}'s constraints "
                f"are implicit")
    inputs = [n for n in mech.input_names if sigma.get(n)]
    if inputs:
        return f"exact inputs (sigma is given for the input(s) {', '.join(inputs)})"
    return None


def _no_priors(run) -> str | None:
    if run.pipeline.parameters.prior is not None:
        return ("a calibration without priors (parameters.prior is given: the stage's own fits would "
                "leave them out)")
    return None


#: What a stage may require: name -> check(run) returning what is missing, in words (None: met).
REQUIREMENTS = {"measured_outputs": _measured_outputs, "explicit_weights": _explicit_weights,
                "no_priors": _no_priors}


def check_declarations(stages, run) -> None:
    """The configured stages' declarations, checked once: conflicts, losses, requirements.

    Raises a :class:`~mechcal.errors.UserError` keyed at the stage's block.
    """
    from ..errors import UserError

    loss = run.pipeline.solver.loss
    names = [type(s).name for s in stages]
    for stage in stages:
        cls = type(stage)
        clash = next((n for n in cls.conflicts if n in names and n != cls.name), None)
        if clash is not None:      # said by the stage that declares it, keyed at its block
            raise run.locate(UserError(f"the {cls.name} stage cannot run with the {clash} stage in one "
                                       f"pipeline (run them in separate pipelines)"), cls.name)
    for stage in stages:
        cls = type(stage)
        if cls.losses is not None and loss not in cls.losses:
            raise run.locate(UserError(
                f"the {cls.name} stage supports the losses {', '.join(cls.losses)}, not solver.loss "
                f"{loss!r} (the calibration's robust fit and this stage's least-squares steps would "
                f"answer different questions)"), cls.name)
        for need in cls.requires:
            if need not in REQUIREMENTS:
                raise UserError(f"stage {cls.name!r} declares an unknown requirement {need!r} (known: "
                                f"{', '.join(REQUIREMENTS)})")
            missing = REQUIREMENTS[need](run)
            if missing:
                raise run.locate(UserError(f"the {cls.name} stage needs {missing}"), cls.name)


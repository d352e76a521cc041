"""The Python API: the same steps as the command line."""

from __future__ import annotations

from .core.calibrate import calibrate
from .core.mechanism import Mechanism
from .simulation import simulate

__all__ = ["load_mechanism", "read_measurements", "calibrate", "run_pipeline", "simulate"]


def load_mechanism(name: str | None = None, design=None, *, symbolic=None, **options) -> Mechanism:
    """A registered mechanism, or one written in YAML, with a design.

    Parameters
    ----------
    name : str, optional
        Registry name (``mechcal plugins`` lists them), e.g. ``"trijoint_900h"``.
    design : str, Path, dict or Design, optional
        Design file or mapping; default the mechanism's own design (for a
        mechanism file: the file's nominal values, pin plate, ...).
    symbolic : str or Path, optional
        A mechanism file (docs/mechanisms.md, "Mechanisms written in YAML")
        instead of ``name``; give exactly one of the two.
    **options
        Mechanism options overriding the design's (e.g. ``assembly_mode=-1``).

    Raises
    ------
    UserError
        Unknown name (the message lists the known ones), a bad mechanism file
        (naming the file, the key and the line) or a bad design.
    mechcal.plugins.PluginError
        The mechanism's plugin broke the contract (a UserError naming the
        plugin, its distribution and the class).
    """
    from dataclasses import replace

    from .errors import UserError
    from .plugins import build_mechanism, check_shapes

    if (name is None) == (symbolic is None):
        raise UserError("give a registered mechanism name or symbolic=<mechanism file>, "
                        + ("not both" if name is not None else "neither is given"))
    if symbolic is None:
        # Built and checked by the registry: a plugin's fault is named as such.
        return build_mechanism(name, design, options)
    from .mechanisms.yaml_mechanism import symbolic_mechanism_class

    cls = symbolic_mechanism_class(symbolic)
    name = cls.name
    mech = cls.from_design(design)
    if options:
        unknown = [k for k in options if k not in cls.option_names]
        if unknown:
            raise UserError(f"unknown option {unknown[0]!r} for {name} "
                            f"(options: {', '.join(cls.option_names) or 'none'})")
        mech = cls(replace(mech.design, options={**mech.design.options, **options}))
    check_shapes(mech)
    return mech


def read_measurements(path, mechanism: Mechanism, units=None):
    """Read measurements from CSV or netCDF (see docs/data.md).

    Parameters
    ----------
    path : str or Path
    mechanism : Mechanism
    units : dict, optional
        ``{"length": "mm", "angle": "rad"}`` of the file, where the file does
        not declare them (a file that does must agree).
    """
    from .io.measurements import read_measurements as _read

    return _read(path, mechanism, units)


def run_pipeline(path_or_dict, output=None, quiet=True):
    """Run a pipeline (a YAML file or its content as a dict); write and return the result."""
    from .pipeline.run import run_pipeline as _run

    return _run(path_or_dict, output=output, quiet=quiet)


def modified_calibration(mechanism: Mechanism, data, result, *, sigma=None, iterations: int = 3,
                         free_directions: int = 2, freed: str = "all", bound_factor: float = 3.0,
                         bounds=None, objectives=(("mean_abs", 1.0), ("max_abs", 1.0)),
                         optimizer: str = "weighted_sum_ga", population: int = 40,
                         evaluations: int = 2000, seed: int = 0, select: str = "weights",
                         selection=None, validation=None, rcond: float = 1e-10,
                         scaling: str = "columns", progress=None):
    """The paper's modified calibration: optimise the weak components of the Newton steps.

    Parameters
    ----------
    mechanism, data
        As for :func:`calibrate`.
    result : Result
        The plain calibration of ``data`` (its free parameters are used, and its
        solution is reported beside the variants).
    sigma : dict, optional
        The same weights as given to :func:`calibrate`.
    iterations, free_directions, freed, bound_factor, bounds
        See :class:`mechcal.core.subspace.SubspaceSpec`.
    objectives : sequence of (name, weight) or (name, weight, options)
        Error norms (``mechcal plugins`` lists them) and their weights (>= 0).
    optimizer : str
        ``weighted_sum_ga`` (the best weighted sum) or ``nsga2`` (the Pareto set).
    population, evaluations, seed
        Optimizer settings; the same seed gives the same result.
    select : str
        ``weights``, ``knee`` or ``<set>:<objective>`` with ``<set>`` one of
        ``calibration``, ``selection``, ``validation``.
    selection, validation : Measurements, optional
        The selection set (chooses the variant) and the test set (reported only).
    progress : callable, optional
        Called with the number of evaluations after each population.

    Returns
    -------
    Result
        ``d`` is the selected variant; ``result.subspace`` holds the variants.
    """
    from .core.calibrate import sigma_in_mechanism_units
    from .core.modified import ObjectiveTerm, modified_result, optimize_subspace
    from .core.problem import CalibrationProblem
    from .core.subspace import SubspaceSpec, WeakSubspace
    from .errors import UserError
    from .plugins import objective_class, optimizer_class

    terms = []
    for entry in objectives:
        name, weight, *rest = entry
        options = rest[0] if rest else {}
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not weight >= 0:
            raise UserError(f"subspace.objectives: weight of {name!r} must be a number >= 0, got {weight!r}")
        terms.append(ObjectiveTerm(objective_class(name)(**options), float(weight)))
    if not terms:
        raise UserError("subspace.objectives: give at least one objective")
    opt_cls = optimizer_class(optimizer)
    if not opt_cls.multi_objective and not any(t.weight > 0 for t in terms):
        raise UserError("subspace.objectives: the weighted sum needs at least one positive weight")
    opt = opt_cls(population=population, evaluations=evaluations, seed=seed)
    spec = SubspaceSpec(iterations, free_directions, freed, bound_factor, bounds)
    weights = sigma_in_mechanism_units(mechanism, sigma, data)
    problem = CalibrationProblem(mechanism, data, result.free, weights)
    space = WeakSubspace(problem, result.d_nominal, spec, rcond=rcond, scaling=scaling)
    outcome = optimize_subspace(space, terms, opt, result.d, rule=select, selection=selection,
                                validation=validation, progress=progress,
                                make_objective=lambda name: objective_class(name)())
    return modified_result(result, problem, outcome, validation)

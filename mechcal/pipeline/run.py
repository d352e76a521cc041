"""Running a pipeline: load, check, calibrate, write, report."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import yaml

from ..errors import UserError
from .schema import Pipeline, parse_pipeline


@dataclass(frozen=True)
class Prepared:
    """A pipeline checked and loaded, ready to calibrate (``mechcal validate`` stops here)."""

    pipeline: Pipeline
    source: str
    base: Path
    mechanism: object
    calibration: object
    validation: object
    provenance: dict
    selection: object = None


def load_pipeline_file(path_or_dict):
    """``(raw dict, source name, base folder, sha256)`` of a pipeline file or mapping."""
    if isinstance(path_or_dict, dict):
        return path_or_dict, "<pipeline>", Path.cwd(), ""
    path = Path(path_or_dict)
    where = str(path)
    if not path.is_file():
        raise UserError("pipeline file not found", where)
    raw_bytes = path.read_bytes()
    try:
        raw = yaml.safe_load(raw_bytes)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        pos = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise UserError(f"not valid YAML{pos}: {getattr(exc, 'problem', '') or exc}", where) from None
    return raw, where, path.parent, hashlib.sha256(raw_bytes).hexdigest()


def prepare(path_or_dict) -> Prepared:
    """Parse and check a pipeline and load its mechanism and data; write nothing."""
    from ..api import load_mechanism, read_measurements
    from ..core.calibrate import resolve_free
    from ..core.data import check_gross_errors

    raw, where, base, digest = load_pipeline_file(path_or_dict)
    pipe = parse_pipeline(raw, where)
    spec = pipe.mechanism
    design = symbolic = None
    prov = {"pipeline_source": where, "pipeline_sha256": digest}
    if (spec.name is None) == (spec.symbolic is None):
        raise UserError("give either 'name' (a registered mechanism) or 'symbolic' (a mechanism "
                        "file), " + ("not both" if spec.name is not None else "none is given"),
                        f"{where}: mechanism")
    if spec.symbolic is not None:
        symbolic = base / spec.symbolic
        if not symbolic.is_file():
            raise UserError(f"mechanism file not found: {symbolic}", f"{where}: mechanism.symbolic")
        prov["mechanism_file_sha256"] = hashlib.sha256(symbolic.read_bytes()).hexdigest()
    if spec.design is not None:
        design = base / spec.design
        if not design.is_file():
            raise UserError(f"design file not found: {design}", f"{where}: mechanism.design")
        prov["design_sha256"] = hashlib.sha256(design.read_bytes()).hexdigest()
    try:
        mech = load_mechanism(spec.name, design, symbolic=symbolic, **spec.options)
    except UserError as exc:
        raise exc.located(f"{where}: mechanism") from None
    default_units = pipe.data.units

    def read(entry, key):
        if entry is None:
            return None
        units = entry.units or default_units
        udict = None if units is None else {k: v for k, v in units.model_dump().items() if v}
        path = base / entry.path
        if not path.is_file():
            raise UserError(f"data file not found: {path}", f"{where}: data.{key}")
        return read_measurements(path, mech, udict)

    cal = read(pipe.data.calibration, "calibration")
    sel = read(pipe.data.selection, "selection")
    val = read(pipe.data.validation, "validation")
    free = pipe.parameters.free
    try:
        # 'identifiable' is resolved on the data by calibrate(); check the names only.
        mask = resolve_free(mech, None if free == "identifiable" else free, pipe.parameters.fixed)
    except UserError as exc:
        raise exc.located(f"{where}: parameters") from None
    m = mech.shape["m"]
    if free != "identifiable" and cal.n * m <= mask.sum():   # the subset is checked by calibrate
        raise UserError(f"{cal.n} poses give {cal.n * m} equations, but {int(mask.sum())} parameters "
                        f"are free: need more than {int(mask.sum())} equations", cal.source)
    if pipe.weights is not None:
        known = mech.input_names + mech.output_names
        for name in pipe.weights.sigma:
            if name not in known:
                raise UserError(f"unknown channel (channels: {', '.join(known)})",
                                f"{where}: weights.sigma.{name}")
    # Every pose must lie in the model's domain at the start values.
    for data in (cal, sel, val):
        if data is not None:
            check_domain(mech, mech.nominal, data)
            residual = mech.f(mech.nominal, data.S, data.V)
            check_gross_errors(residual, data, pipe.solver.outlier_factor, mech.length_unit)
    if pipe.subspace is not None:
        check_subspace(pipe.subspace, mech, int(mask.sum()), cal, sel, val, where)
    for key, data in (("selection", sel), ("validation", val)):
        if data is not None:
            prov[f"{key}_source"], prov[f"{key}_sha256"] = data.source, data.sha256
    return Prepared(pipe, where, base, mech, cal, val, prov, sel)


def check_subspace(stage, mech, n_free, cal, sel, val, where):
    """Everything about the subspace stage that can be checked before calibrating."""
    from ..core.modified import ObjectiveTerm, parse_rule
    from ..plugins import objective_class, optimizer_class

    key = f"{where}: subspace"
    if stage.free_directions > n_free:
        raise UserError(f"{stage.free_directions} is more than the {n_free} free parameters",
                        f"{key}.free_directions")
    terms = []
    for j, spec in enumerate(stage.objectives):
        try:
            objective = objective_class(spec.name)(**spec.options)
        except UserError as exc:
            raise exc.located(f"{key}.objectives.{j}") from None
        if objective.needs_lines and (cal.line is None or not (cal.line != "").any()):
            raise UserError(f"objective {spec.name!r} needs line labels (a 'line' column) in the "
                            f"calibration data", f"{cal.source} (from {key}.objectives.{j})")
        terms.append(ObjectiveTerm(objective, spec.weight))
    try:
        opt_cls = optimizer_class(stage.optimizer.name)
    except UserError as exc:
        raise exc.located(f"{key}.optimizer.name") from None
    if not opt_cls.multi_objective and not any(t.weight > 0 for t in terms):
        raise UserError("the weighted sum needs at least one positive weight", f"{key}.objectives")
    present = {"calibration": cal, "selection": sel, "validation": val}
    try:
        parse_rule(stage.select, terms, {k for k, v in present.items() if v is not None},
                   lambda name: objective_class(name)(),
                   {k for k, v in present.items()
                    if v is not None and v.line is not None and bool((v.line != "").any())})
    except UserError as exc:
        raise UserError(exc.bare_message.removeprefix("subspace.select: "), f"{key}.select") from None


def check_domain(mech, d, data):
    """Raise naming the poses (by label) that are outside the mechanism's domain at ``d``."""
    from ..errors import DomainError, describe_rows

    try:
        mech.check_domain(d, data.S, data.V)
    except DomainError as exc:
        labels = data.pose[list(exc.poses)]
        raise DomainError(f"{len(labels)} pose(s) outside the domain of {mech.name} at the design "
                          f"values (unreachable or on another assembly branch): poses "
                          f"{describe_rows(labels)}", exc.poses, data.source) from None


def output_directory(prep: Prepared, output=None, relative_to=None) -> Path:
    if output is not None:
        return Path(output)
    out = Path(prep.pipeline.output.directory)
    return out if out.is_absolute() else (relative_to or prep.base) / out


def run_pipeline(path_or_dict, output=None, quiet=True, relative_to=None):
    """Run a pipeline; write ``results.nc`` and ``parameters.csv``; return the Result.

    Parameters
    ----------
    path_or_dict : str, Path or dict
        The pipeline file (paths in it are relative to its folder) or its content.
    output : str or Path, optional
        Output directory, overriding the pipeline's ``output.directory``.
    quiet : bool
        If False, print the report to stdout.
    relative_to : Path, optional
        Folder that a relative ``output.directory`` is resolved against
        (default: the pipeline's folder).
    """
    from ..core.calibrate import calibrate
    from ..io.results import write_results
    from ..report import format_report

    prep = prepare(path_or_dict)
    pipe = prep.pipeline
    s = pipe.solver
    sigma = None if pipe.weights is None or not pipe.weights.sigma else dict(pipe.weights.sigma)
    result = calibrate(prep.mechanism, prep.calibration, free=pipe.parameters.free,
                       fixed=pipe.parameters.fixed, sigma=sigma, max_iterations=s.max_iterations,
                       ftol=s.ftol, xtol=s.xtol, rcond=s.rcond, scaling=s.scaling,
                       chunk_size=s.chunk_size, outlier_factor=s.outlier_factor,
                       validation=prep.validation,
                       provenance=prep.provenance)
    if pipe.subspace is not None:
        result = _run_subspace(prep, result, sigma, quiet)
    out = output_directory(prep, output, relative_to)
    files = write_results(result, out)
    if not quiet:
        print(format_report(result, correlation_threshold=pipe.report.correlation_threshold))
        print("Wrote " + ", ".join(str(f) for f in files))
    return result


def _run_subspace(prep: Prepared, result, sigma, quiet):
    import sys

    from tqdm import tqdm

    from ..api import modified_calibration

    stage, solver = prep.pipeline.subspace, prep.pipeline.solver
    opt = stage.optimizer
    bar = tqdm(total=opt.evaluations, desc=f"subspace ({opt.name})", unit="eval", file=sys.stderr,
               disable=quiet or not sys.stderr.isatty(), leave=False)
    done = [0]

    def progress(n):
        bar.update(min(n, opt.evaluations) - done[0])
        done[0] = min(n, opt.evaluations)

    try:
        return modified_calibration(
            prep.mechanism, prep.calibration, result, sigma=sigma, iterations=stage.iterations,
            free_directions=stage.free_directions, freed=stage.freed,
            bound_factor=stage.bound_factor, bounds=stage.bounds,
            objectives=[(o.name, o.weight, o.options) for o in stage.objectives],
            optimizer=opt.name, population=opt.population, evaluations=opt.evaluations,
            seed=opt.seed, select=stage.select, selection=prep.selection,
            validation=prep.validation, rcond=solver.rcond, scaling=solver.scaling,
            progress=progress)
    finally:
        bar.close()

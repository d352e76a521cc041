"""Running a pipeline: read the file, load the mechanism and data, check every stage, run them, write.

The steps, in order (``mechcal validate`` stops after the checks, writing nothing):

1. the pipeline file through mechcal's YAML front end and the pipeline model
   (built from the registered stages);
2. the mechanism (a registered name or a mechanism file, with a design and
   options) and the data sets, each read and checked;
3. ``check`` of every stage the pipeline configures (the calibration first);
4. ``run`` of each stage in order, each on the result of the one before;
5. the results directory written whole (:func:`mechcal.io.results.write_results`),
   then the report printed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from .. import dataset as _dataset  # noqa: F401  (provides Result.dataset)
from .._version import __version__
from ..core.data import combine
from ..errors import FitFailed, UserError, checkpoint
from ..io import yamlfile
from ..io.measurements import read_file_bytes, read_measurements
from ..io.results import write_results
from ..io.userfiles import check_name, check_output, command_files
from ..plugins import load_mechanism, registry
from ..report import collect, format_report, report_files
from ..stages.base import Run, check_declarations
from .schema import parse_pipeline

#: Data sets a pipeline may name, besides the calibration data.
DATA_SETS = ("calibration", "selection", "validation")


@dataclass(frozen=True)
class Prepared:
    """A pipeline checked and loaded, ready to run (``mechcal validate`` stops here)."""

    run: Run
    base: Path
    stages: list

    @property
    def pipeline(self):
        return self.run.pipeline

    @property
    def mechanism(self):
        return self.run.mechanism

    @property
    def calibration(self):
        return self.run.data["calibration"]

    @property
    def validation(self):
        return self.run.data.get("validation")

    @property
    def selection(self):
        return self.run.data.get("selection")

    @property
    def source(self) -> str:
        return self.run.source


def load_pipeline_file(path_or_dict):
    """``(raw dict, source name, base folder, sha256, document)`` of a pipeline file or mapping."""
    if isinstance(path_or_dict, dict):
        return path_or_dict, "<pipeline>", Path.cwd(), "", None
    path = Path(path_or_dict)
    doc = yamlfile.load_file(path, "pipeline file")
    return doc.data, str(path), path.parent, doc.sha256, doc


def _read_named(path: Path, where: str, key: str) -> tuple[bytes, str]:
    """The bytes and SHA-256 of a file the pipeline names (``where``, ``key``: where it names it)."""
    try:
        return read_file_bytes(path, str(path))
    except UserError as exc:         # (missing, a directory, a pipe, too large: said at the key)
        raise UserError(f"{exc.bare_message}: {path}", where, key=key) from None


def _file_digest(path: Path, where: str, key: str) -> str:
    """The SHA-256 of a file the pipeline names (``where``, ``key``: where it names it)."""
    return _read_named(path, where, key)[1]


def prepare(path_or_dict, quiet: bool = True) -> Prepared:
    """Parse and check a pipeline and load its mechanism and data; write nothing."""
    raw, where, base, digest, doc = load_pipeline_file(path_or_dict)
    reg = registry()
    stage_classes = tuple(reg.stages())
    pipe = parse_pipeline(raw, where, stage_classes, doc)
    spec = pipe.mechanism
    design = symbolic = None
    prov = {"mechcal_version": __version__, "pipeline_source": where, "pipeline_sha256": digest}
    if (spec.name is None) == (spec.symbolic is None):
        raise UserError("give either 'name' (a registered mechanism) or 'symbolic' (a mechanism "
                        "file), " + ("not both" if spec.name is not None else "none is given"),
                        where, key="mechanism")
    if spec.symbolic is not None:
        symbolic = base / spec.symbolic
        # The digest and the text from one read: results that rebuild their mechanism without the
        # file (mechcal.load_results) check the text against the digest.
        raw_mech, prov["mechanism_file_sha256"] = _read_named(symbolic, where, "mechanism.symbolic")
        prov["mechanism_file_text"] = raw_mech.decode("utf-8", "replace")
    if spec.design is not None:
        design = base / spec.design
        prov["design_sha256"] = _file_digest(design, where, "mechanism.design")
    try:
        mech = load_mechanism(spec.name, design, symbolic=symbolic, **spec.options)
    except UserError as exc:
        raise exc.under("mechanism").located(where) from None
    default_units = pipe.data.units
    data = {}
    for key in DATA_SETS:
        entries = getattr(pipe.data, key)
        if entries is None:
            continue
        parts = []
        for i, entry in enumerate(entries):
            at = f"data.{key}" if len(entries) == 1 else f"data.{key}[{i}]"
            units = entry.units or default_units
            udict = None if units is None else {k: v for k, v in units.model_dump().items() if v}
            path = base / entry.file
            if not os.path.lexists(path):
                raise UserError(f"data file not found: {path}", where, key=at)
            checkpoint("reading")
            try:
                parts.append(read_measurements(path, mech, udict, unmeasured=entry.unmeasured))
            except UserError as exc:      # a keyword's error (unmeasured) is the pipeline's key
                raise exc.under(at).located(where) from None
        try:
            data[key] = combine(parts)
        except UserError as exc:
            raise exc.located(where) from None
    for key in ("selection", "validation"):
        if key in data:
            prov[f"{key}_source"], prov[f"{key}_sha256"] = data[key].source, data[key].sha256
    run = Run(pipe, where, mech, data, reg, prov, quiet, document=doc)
    stages = [cls(settings) for cls in stage_classes
              if (settings := cls.configured(pipe)) is not None]
    check_declarations(stages, run)
    for stage in stages:
        stage.check(run)
    return Prepared(run, base, stages)


def output_directory(prep: Prepared, output=None, relative_to=None) -> Path:
    if output is not None:
        if not str(output).strip():
            raise UserError("the output directory is an empty name", key="--output")
        return Path(output)
    out = Path(prep.pipeline.output.directory)
    return out if out.is_absolute() else (relative_to or prep.base) / out


def run_stages(prep: Prepared):
    """Run every configured stage of ``prep`` in order; ``(result, failed verdict or None)``.

    A fit whose verdict is ``fails`` stops there: no later stage runs on it.
    Writes nothing (``mechcal study`` runs its cases through this).
    """
    run = prep.run
    for stage in prep.stages:
        run.result = stage.run(run)
        verdict = run.result.verdict
        if verdict is not None and verdict.code == "fails":
            return run.result, verdict
    return run.result, None


def run_pipeline(path_or_dict, output=None, quiet=True, relative_to=None, keep_failed=False, report=True):
    """Run a pipeline; write ``results.nc``, ``parameters.csv`` and ``report.html``; return the Result.

    A calibration whose verdict is ``fails`` (:mod:`mechcal.core.verdict`)
    stops the pipeline with :class:`~mechcal.errors.FitFailed` and writes
    nothing, unless ``keep_failed``: then the results are written, marked
    ``verdict = "fails"``, and FitFailed is raised after writing them.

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
    report : bool
        Write ``report.html`` and ``figures/*.png`` with the results (``mechcal run --no-report``: False).

    The output directory may not hold any file the pipeline reads
    (:func:`mechcal.io.userfiles.check_output`).
    """
    with command_files():
        return _run_pipeline(path_or_dict, output, quiet, relative_to, keep_failed, report)


def _run_pipeline(path_or_dict, output, quiet, relative_to, keep_failed, report):
    prep = prepare(path_or_dict, quiet)
    out = output_directory(prep, output, relative_to)     # checked before any work is done
    key = None if output is not None else "output.directory"
    if out.exists() and not out.is_dir():
        raise UserError("is not a directory: refusing to replace it", str(out), key=key)
    check_name(out, key=key)
    check_output(out, key, directory=True)
    run = prep.run
    result, failed = run_stages(prep)
    cal = run.data["calibration"]
    if failed is not None and not keep_failed:
        raise FitFailed(f"{failed.text()} (nothing written; --keep-failed writes the failed results)",
                        cal.source, result)
    threshold = prep.pipeline.report.correlation_threshold
    # The evidence (errors at the design values, per data set) serves the reports only.
    evidence = collect(result, run.mechanism, run.data) if report or not quiet else None
    html = report_files(result, correlation_threshold=threshold, evidence=evidence) if report else None
    files = write_results(result, out, report=html)
    if not quiet:
        print(format_report(result, correlation_threshold=threshold, evidence=evidence))
        figs = [f for f in files if f.parent.name == "figures"]
        print("Wrote " + ", ".join(str(f) for f in files if f not in figs)
              + (f" and {len(figs)} figures in {out / 'figures'}" if figs else ""))
    if failed is not None:
        raise FitFailed(f"{failed.text()} (the results are written, marked failed)", cal.source,
                        result, files)
    return result

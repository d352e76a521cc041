"""Running a pipeline: its spec, its inputs, the run checked, the stages run, the results written.

The steps, in order (``mechcal validate`` stops after the checks, writing nothing):

1. :func:`~mechcal.pipeline.load.load_spec`: the pipeline file through mechcal's
   YAML front end and the pipeline model (built from the registered stages);
2. :func:`~mechcal.pipeline.load.load_inputs`: the mechanism and the data sets,
   each read and checked (or given in memory);
3. :func:`build_run`: the stages' declarations and each stage's ``check`` (the calibration first);
4. ``run`` of each stage in order, each on the result of the one before;
5. the results directory written whole (:func:`mechcal.io.results.write_results`),
   then the report printed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .. import dataset as _dataset  # noqa: F401  (provides Result.dataset)
from ..errors import FitFailed, UserError
from ..io.results import write_results
from ..io.userfiles import check_name, check_output, command_files
from ..plugins import registry
from ..report import collect, format_report, report_files
from ..stages.base import Run, check_declarations
from .load import DATA_SETS, Inputs, Spec, load_inputs, load_spec  # noqa: F401 (DATA_SETS re-exported)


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


def build_run(spec: Spec, inputs: Inputs, quiet: bool = True) -> Prepared:
    """The run of ``spec`` on ``inputs`` and its stages, every stage's declarations and checks passed."""
    run = Run(spec.pipeline, spec.source, inputs.mechanism, inputs.data, registry(), inputs.provenance, quiet,
              document=spec.document)
    stages = [cls(settings) for cls in spec.stage_classes
              if (settings := cls.configured(spec.pipeline)) is not None]
    check_declarations(stages, run)
    for stage in stages:
        stage.check(run)
    return Prepared(run, spec.base, stages)


def prepare(path_or_dict, quiet: bool = True, data: dict | None = None, design=None) -> Prepared:
    """Parse and check a pipeline and load its mechanism and data; write nothing.

    ``data``: data sets already in memory by role (``calibration``, ``selection``,
    ``validation``), read from no file; ``design``: a Design or mapping instead of
    the design file the pipeline names (see :func:`mechcal.pipeline.load.load_inputs`).
    """
    spec = path_or_dict if isinstance(path_or_dict, Spec) else load_spec(path_or_dict)
    return build_run(spec, load_inputs(spec, data, design), quiet)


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


def run_pipeline(path_or_dict, output=None, quiet=True, relative_to=None, keep_failed=False, report=True,
                 data: dict | None = None, design=None):
    """Run a pipeline; write ``results.nc``, ``parameters.csv`` and ``report.html``; return the Result.

    A calibration whose verdict is ``fails`` (:mod:`mechcal.core.verdict`)
    stops the pipeline with :class:`~mechcal.errors.FitFailed` and writes
    nothing, unless ``keep_failed``: then the results are written, marked
    ``verdict = "fails"``, and FitFailed is raised after writing them.

    Parameters
    ----------
    path_or_dict : str, Path, dict or Spec
        The pipeline file (paths in it are relative to its folder), its content, or
        its :class:`~mechcal.pipeline.load.Spec`.
    output : str or Path, optional
        Output directory, overriding the pipeline's ``output.directory``.
    quiet : bool
        If False, print the report to stdout.
    relative_to : Path, optional
        Folder that a relative ``output.directory`` is resolved against
        (default: the pipeline's folder).
    report : bool
        Write ``report.html`` and ``figures/*.png`` with the results (``mechcal run --no-report``: False).
    data : dict, optional
        Data sets already in memory by role (``calibration``, ``selection``, ``validation``:
        Measurements or lists of them), instead of the files the pipeline names; recorded as
        ``<memory: ROLE>`` with the SHA-256 of the CSV bytes they would be written as.
    design : Design or dict, optional
        The design instead of the design file the pipeline names.

    The output directory may not hold any file the pipeline reads
    (:func:`mechcal.io.userfiles.check_output`).
    """
    with command_files():
        return _run_pipeline(path_or_dict, output, quiet, relative_to, keep_failed, report, data, design)


def _run_pipeline(path_or_dict, output, quiet, relative_to, keep_failed, report, data, design):
    prep = prepare(path_or_dict, quiet, data, design)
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
    html = report_files(result, run.mechanism, run.data, correlation_threshold=threshold,
                        evidence=evidence) if report else None
    files = write_results(result, out, report=html)
    if not quiet:
        print(format_report(result, correlation_threshold=threshold, mechanism=run.mechanism, data=run.data,
                            evidence=evidence))
        figs = [f for f in files if f.parent.name == "figures"]
        print("Wrote " + ", ".join(str(f) for f in files if f not in figs)
              + (f" and {len(figs)} figures in {out / 'figures'}" if figs else ""))
    if failed is not None:
        raise FitFailed(f"{failed.text()} (the results are written, marked failed)", cal.source,
                        result, files)
    return result

"""``mechcal run`` and ``mechcal validate``."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

EXAMPLES = ("trijoint_900h",)


def add(sub) -> None:
    run = sub.add_parser("run", help="run a calibration pipeline")
    src = run.add_mutually_exclusive_group(required=True)
    src.add_argument("pipeline", nargs="?", help="pipeline YAML file")
    src.add_argument("--example", choices=EXAMPLES, help="run a bundled example")
    run.add_argument("--output", "-o", help="output directory (overrides output.directory)")
    run.add_argument("--quiet", "-q", action="store_true", help="print no report")
    run.add_argument("--no-report", dest="report", action="store_false",
                     help="write no report.html and figures/ (results.nc and parameters.csv only)")
    run.set_defaults(handler=_run)
    run.add_argument("--keep-failed", action="store_true",
                     help="write the results of a calibration that fails its verdict (marked failed; "
                          "the exit status is still 2)")

    val = sub.add_parser("validate", help="check a pipeline, its mechanism and data, without running")
    val.add_argument("pipeline")
    val.set_defaults(handler=_validate)



def _run(args) -> int:
    from ..pipeline.run import run_pipeline

    if args.example:
        ref = resources.files("mechcal") / "examples" / args.example / "pipeline.yaml"
        with resources.as_file(ref) as path:
            # The package folder may be read-only: results go below the current folder.
            output = args.output or Path.cwd() / f"{args.example}-results"
            run_pipeline(path, output=output, quiet=args.quiet, keep_failed=args.keep_failed,
                         report=args.report)
        return 0
    run_pipeline(args.pipeline, output=args.output, quiet=args.quiet, keep_failed=args.keep_failed,
                 report=args.report)
    return 0


def _validate(args) -> int:
    from ..pipeline.run import output_directory, prepare

    prep = prepare(args.pipeline)
    mech, cal, val = prep.mechanism, prep.calibration, prep.validation
    print(f"{prep.source}: OK: {mech.name} with {len(mech.parameter_names)} parameters; "
          f"calibration {cal.source} ({cal.n} poses)"
          + (f"; validation {val.source} ({val.n} poses)" if val is not None else "")
          + f"; results would go to {output_directory(prep)}")
    return 0



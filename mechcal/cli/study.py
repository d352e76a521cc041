"""``mechcal study``: a grid of simulated calibration cases, on Dask or in this process, resumable."""

from __future__ import annotations


def add(sub) -> None:
    st = sub.add_parser("study", help="run a study: a grid of simulated calibrations, one dataset",
                        description="Run every case of a study file (docs/design.md, 'Studies') and write "
                                    "one netCDF dataset with a dimension per axis. Finished cases are kept "
                                    "in OUTPUT.work/ and skipped when the study is run again.")
    st.add_argument("study", help="study YAML file")
    st.add_argument("--output", "-o", help="dataset to write (default: the study's output, else "
                                           "<study>.nc beside the study file)")
    st.add_argument("--scheduler", metavar="ADDRESS",
                    help="address of a running Dask scheduler (e.g. tcp://127.0.0.1:8786); its workers "
                         "must see the study's files at the same paths")
    st.add_argument("--workers", type=int, default=2, metavar="N",
                    help="worker processes of the local Dask cluster, one thread each (default 2)")
    st.add_argument("--in-process", action="store_true",
                    help="run the cases in this process, one after another (also without Dask)")
    st.add_argument("--quiet", "-q", action="store_true", help="no progress bar and no summary")
    st.set_defaults(handler=_study)


def _study(args) -> int:
    from ..study import dask_available, run_study

    note = ""
    if not args.in_process and args.scheduler is None and not dask_available():
        note = ' (Dask is not installed: pip install "mechcal[dask]" to run on worker processes)'
    run = run_study(args.study, args.output, scheduler=args.scheduler, workers=args.workers,
                    in_process=args.in_process, progress=False if args.quiet else None)
    if not args.quiet:
        errors = f"; {run.errors} raised (see the variable 'error')" if run.errors else ""
        cases = f"{run.n_cases} case{'s' if run.n_cases != 1 else ''}"
        print(f"Wrote {run.output}: {cases} ({run.reused} from {run.output.name}.work, "
              f"{run.computed} run{errors}) in {run.wall_time:.1f} s, {run.executor}{note}")
    return 0

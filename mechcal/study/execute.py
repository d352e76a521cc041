"""Running a study: in this process or on Dask, resumable, the dataset written whole at the end.

Every finished case is written at once to the work folder beside the output
(``study.nc.work/<key>.json``, one small file per case, keyed by a hash of
the case's whole definition and mechcal's version).  A study run again skips
the cases whose record is there: a study killed halfway goes on where it
stopped, and a study grown by a few values of an axis runs only the new
cases.  ``study.nc`` is written once every case has its record.

On Dask (``pip install "mechcal[dask]"``) the cases go to a
``LocalCluster`` of worker processes on this machine, or to the cluster of
an existing scheduler (``scheduler=ADDRESS``; the workers must see the
study's files at the same paths); the records come back as they finish.
Without Dask, or ``in_process=True``, the cases run here one after another:
the same records, the same dataset.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from .._version import __version__
from ..errors import UserError
from ..io.atomic import writable_target
from ..io.userfiles import check_name, check_output, command_files
from . import records as records_
from .case import run_case
from .dataset import study_dataset, write_dataset
from .plan import Plan, load_study
from .scheduler import CONNECT_TIMEOUT, connect, probe  # noqa: F401  (CONNECT_TIMEOUT: public)

#: Most local worker processes.
MAX_WORKERS = 64
#: Test hook: exit the process (as a kill would) after this many cases are recorded.
EXIT_AFTER_ENV = "MECHCAL_TEST_STUDY_EXIT_AFTER"


@dataclass(frozen=True)
class StudyRun:
    """What :func:`run_study` did.

    Attributes
    ----------
    dataset : xarray.Dataset
    output : Path
    n_cases, reused, computed, errors : int
        Cases in the study; found in the work folder; run now; that raised.
    executor : str
        Where the cases ran (``in-process``, ``LocalCluster (2 workers)``, ``scheduler ADDRESS``).
    wall_time : float
        Seconds for the whole run.
    """

    dataset: object
    output: Path
    n_cases: int
    reused: int
    computed: int
    errors: int
    executor: str
    wall_time: float


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def run_study(path, output=None, *, scheduler=None, workers=2, in_process=False, progress=None) -> StudyRun:
    """Run the study file ``path``; write its dataset (default ``<study>.nc``) and return it.

    Parameters
    ----------
    path : str or Path
        The study file (docs/design.md, "Studies").
    output : str or Path, optional
        The dataset to write (overrides the study's ``output``).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``).
    workers : int
        Worker processes of the local cluster (one thread each).
    in_process : bool
        Run the cases in this process (also what happens without Dask).
    progress : bool, optional
        Show a progress bar (default: when stderr is a terminal).

    Raises
    ------
    UserError
        A bad study file (naming the file, key and line), a scheduler that
        does not answer, too many cases, an unwritable output, an output (or
        its work folder) that is one of the files the study reads.
    """
    with command_files():
        return _run_study(path, output, scheduler, workers, in_process, progress)


def _run_study(path, output, scheduler, workers, in_process, progress) -> StudyRun:
    t0 = time.perf_counter()
    if scheduler is not None and in_process:
        raise UserError("give --scheduler or --in-process, not both", key="--scheduler")
    if scheduler is not None and not dask_available():
        raise UserError('--scheduler needs Dask: pip install "mechcal[dask]"', key="--scheduler")
    if scheduler is not None:
        probe(scheduler)            # before the study is read: a scheduler that is not one is said at once
    plan = load_study(path, output)
    if not 1 <= int(workers) <= MAX_WORKERS:
        raise UserError(f"must be from 1 to {MAX_WORKERS}, got {workers}", key="--workers")
    key = "--output" if output is not None else "output"
    check_name(plan.output, key=key, extra=len(plan.work.name) - len(plan.output.name))
    writable_target(plan.output, key)
    work = plan.work
    check_output(work, key, directory=True)
    if work.exists() and not work.is_dir():
        raise UserError("the work folder is a file: refusing to replace it", str(work))
    tasks, order = {}, []
    for _, overrides in plan.cases():
        task = plan.task(overrides)
        order.append(task["key"])
        tasks.setdefault(task["key"], task)          # the same case twice runs once
    records = {key: rec for key in tasks
               if (rec := records_.recorded(work, key, plan.metrics, __version__)) is not None}
    todo = [tasks[k] for k in tasks if k not in records]
    use_dask = not in_process and (scheduler is not None or dask_available())
    executor = "in-process" if todo else "nothing to run"
    bar = _progress(len(tasks), len(records), progress)
    stop_after = int(os.environ.get(EXIT_AFTER_ENV, "0") or 0)
    done_now = [0]

    def finished(text: str):
        try:
            version = json.loads(text).get("mechcal_version")
        except (ValueError, AttributeError):
            version = None
        if version != __version__:
            raise UserError(f"a worker runs mechcal {version}, this is {__version__}: "
                            f"install the same version on the workers", key="--scheduler")
        rec = records_.parse(text, None, plan.metrics, "a worker")
        if rec["key"] not in tasks:
            raise UserError("a worker returned the record of a case this study does not have",
                            key="--scheduler")
        records_.write(work, rec["key"], text)
        records[rec["key"]] = rec
        bar.update(1)
        done_now[0] += 1
        if stop_after and done_now[0] >= stop_after:
            os._exit(3)                              # as a kill would: no clean-up, no dataset

    try:
        if todo and use_dask:
            executor = _run_dask(todo, finished, scheduler, int(workers))
        else:
            for task in todo:
                finished(run_case(task))
    finally:
        bar.close()
    ordered = [records[k] for k in order]
    ds = study_dataset(plan, ordered)
    write_dataset(ds, plan.output)
    return StudyRun(ds, plan.output, plan.n_cases, len(tasks) - len(todo), len(todo),
                    ds.attrs["n_errors"], executor, time.perf_counter() - t0)


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress(total, initial, progress):
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="case", desc="study", file=sys.stderr, smoothing=0.1)


def _run_dask(tasks, finished, scheduler, workers) -> str:
    """Run ``tasks`` on Dask, calling ``finished(record)`` as each completes; the executor's name."""
    import logging

    import dask
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    scratch = contextlib.ExitStack()
    if scheduler is not None:
        client = connect(scheduler)
        name = f"scheduler {scheduler}"
    else:
        # Dask's scratch space (the workers' folders, its lock files) is a temporary folder of the
        # study's, removed with it: nothing is left in the system's temporary folder.
        folder = scratch.enter_context(tempfile.TemporaryDirectory(prefix="mechcal-dask-",
                                                                   ignore_cleanup_errors=True))
        scratch.enter_context(dask.config.set({"temporary-directory": folder}))
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=logging.ERROR, local_directory=folder)
        client = Client(cluster, set_as_default=False)
        name = f"LocalCluster ({workers} worker{'s' if workers > 1 else ''})"
    failed = []
    try:
        n_workers = max(1, len(client.scheduler_info().get("workers", {})) or workers)
        pending = iter(tasks)
        window = max(8, 4 * n_workers)         # a bounded number in flight: memory, and a kill loses little
        first = [client.submit(run_case, t, key=f"mechcal-case-{t['key']}", pure=False)
                 for _, t in zip(range(window), pending)]
        queue = as_completed(first, loop=client.loop)
        for future in queue:
            try:
                finished(future.result())
            except UserError:
                raise
            except Exception as exc:           # the worker died: not the case's fault, not recorded
                failed.append(f"{type(exc).__name__}: {exc}")
            future.release()
            nxt = next(pending, None)
            if nxt is not None:
                queue.add(client.submit(run_case, nxt, key=f"mechcal-case-{nxt['key']}", pure=False))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        scratch.close()
    if failed:
        raise UserError(f"{len(failed)} case(s) could not run on the cluster (first: {failed[0]}); the "
                        f"finished cases are kept: run the study again to retry them")
    return name


__all__ = ["run_study", "StudyRun", "Plan", "load_study", "dask_available"]

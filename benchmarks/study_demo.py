"""Studies on Dask, shown: identical datasets on a LocalCluster and in-process, a killed study resumed,
a calibrability map with its time, the accuracy, Monte Carlo and effect studies, bad input.

    python benchmarks/study_demo.py [--workers 2] [--skip-effect] [--skip-scheduler] [--keep DIR]

Steps (each prints its figures; the last line is a summary):

1. examples/studies/accuracy_grid.yaml (20 machines x 2 noise levels x 5 pose counts = 200 cases) on
   a LocalCluster of ``--workers`` processes and in-process: the datasets must be identical, the
   timing variables aside; the medians of validation_rms per noise level and pose count.
2. The same study on the cluster, the process killed (SIGKILL) once about half the cases are
   recorded, then run again: how many cases it found and how many it ran; the result identical.
3. examples/studies/calibrability_map.yaml (Trijoint l3 x l4, 20 x 20 = 400 designs, no fit): the
   time, and C and O1 over the grid.
4. examples/studies/monte_carlo.yaml (200 noise draws on one machine): the spread of the parameter
   errors over the reported standard errors (limit 15 %).
5. examples/studies/accuracy.yaml and (unless --skip-effect) examples/studies/effect_study.yaml.
6. A running scheduler (``dask scheduler`` and ``dask worker`` on 127.0.0.1, unless
   --skip-scheduler): the small study through --scheduler, identical to in-process.
7. Bad input: an unknown axis key, a scheduler that does not answer, too many cases: one line, exit 2.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _common import git_state  # noqa: E402

from mechcal.study import without_timing  # noqa: E402

STUDIES = ROOT / "examples" / "studies"


def mechcal_cli(*args, env=None, timeout=3600):
    env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "mechcal.cli", *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=timeout)
    return proc, time.perf_counter() - t0


def run(study, out, *extra):
    proc, wall = mechcal_cli("study", STUDIES / study, "-o", out, "--quiet", *extra)
    if proc.returncode != 0:
        raise SystemExit(f"{study} {' '.join(extra)}: exit {proc.returncode}\n{proc.stderr}")
    return xr.load_dataset(out, engine="h5netcdf"), wall


def identical(a, b) -> bool:
    return without_timing(a).identical(without_timing(b))


def children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (from /proc), to end what a killed study left behind."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            kids = Path(f"/proc/{p}/task/{p}/children").read_text().split()
        except OSError:
            kids = []
        out += [int(k) for k in kids]
        todo += [int(k) for k in kids]
    return out


def step_cluster_vs_in_process(tmp, workers):
    print("\n== 1. accuracy_grid.yaml: 200 cases on a LocalCluster and in-process ==")
    dask, t_dask = run("accuracy_grid.yaml", tmp / "dask.nc", "--workers", workers)
    local, t_local = run("accuracy_grid.yaml", tmp / "local.nc", "--in-process")
    same = identical(dask, local)
    print(f"LocalCluster ({workers} workers): {t_dask:.1f} s; in-process: {t_local:.1f} s "
          f"(median case {np.median(dask.run_time):.3f} s on a worker, {np.median(local.run_time):.3f} s "
          f"in-process); errors {dask.attrs['n_errors']}; identical datasets (timing aside): {same}")
    med = dask.validation_rms.median("machine")
    print("median validation_rms over 20 machines [um] (rows: noise; columns: poses "
          f"{', '.join(map(str, dask['count'].values))})")
    for noise in med.noise.values:
        print(f"  {noise:>4}: " + "  ".join(f"{v:6.3f}" for v in med.sel(noise=noise).values))
    z = dask.parameter_error_over_sigma
    print(f"parameter_error_over_sigma: median {float(z.median()):.2f} (about 1 when the standard errors "
          f"are right); verdicts: {dict(zip(*np.unique(dask.verdict.values, return_counts=True)))}")
    return same, dask


def step_kill_and_resume(tmp, workers, reference):
    print("\n== 2. the same study killed halfway, then run again ==")
    out = tmp / "killed.nc"
    work = tmp / "killed.nc.work"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = ["study", str(STUDIES / "accuracy_grid.yaml"), "-o", str(out), "--quiet",
            "--workers", str(workers)]
    proc = subprocess.Popen([sys.executable, "-m", "mechcal.cli", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    t0 = time.perf_counter()
    while proc.poll() is None and len(list(work.glob("*.json"))) < 100 and time.perf_counter() - t0 < 1200:
        time.sleep(0.2)
    left = children(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(2.0)
    alive = [p for p in left if Path(f"/proc/{p}").exists()]
    for p in alive:                          # the cluster's processes of the killed study (ours)
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    n_before = len(list(work.glob("*.json")))
    print(f"killed after {time.perf_counter() - t0:.1f} s with {n_before} of 200 cases recorded, "
          f"no {out.name}: {not out.exists()}; worker processes left running by the kill: {len(alive)} "
          f"(ended)")
    proc2, wall = mechcal_cli("study", STUDIES / "accuracy_grid.yaml", "-o", out, "--workers", workers)
    print(f"run again: {proc2.stdout.strip()}")
    ds = xr.load_dataset(out, engine="h5netcdf")
    same = identical(ds, reference)
    ran = 200 - n_before
    ok = f"{n_before} from killed.nc.work, {ran} run" in proc2.stdout and same
    print(f"cases recomputed: {ran} (= 200 - {n_before}); identical to the uninterrupted run: {same}")
    return ok


def step_map(tmp, workers):
    print("\n== 3. calibrability_map.yaml: Trijoint l3 x l4, 20 x 20 designs, no fit ==")
    ds, wall = run("calibrability_map.yaml", tmp / "map.nc", "--workers", workers)
    _, wall_in = run("calibrability_map.yaml", tmp / "map_in.nc", "--in-process")
    C = ds.calibrability
    best = C.where(np.isfinite(C)).argmin(...)
    print(f"{ds.attrs['n_cases']} designs in {wall:.1f} s on the cluster ({wall_in:.1f} s in-process; "
          f"median case {np.median(ds.run_time) * 1000:.1f} ms); unreachable designs: {ds.attrs['n_errors']}")
    print(f"C (SI) from {float(C.min()):.3g} to {float(C.max()):.3g}; least at l3 = "
          f"{float(ds.l3[best['l3']]):.1f} mm, l4 = {float(ds.l4[best['l4']]):.1f} mm; nominal design "
          f"(1200, 700) about {float(C.interp(l3=1200.0, l4=700.0)):.3g}")
    print("C / 1e6 over every 4th l3 (rows) and l4 (columns):")
    print("        " + " ".join(f"{v:7.1f}" for v in ds.l4.values[::4]))
    for i in range(0, 20, 4):
        print(f"  {float(ds.l3[i]):6.1f}" + " ".join(f"{v / 1e6:7.3f}" for v in C.values[i, ::4]))
    print(f"O1 (unit-free) from {float(ds.O1.min()):.4f} to {float(ds.O1.max()):.4f}; predicted "
          f"positioning uncertainty (2 um probing) {float(ds.predicted_validation_rms.min()):.3f}-"
          f"{float(ds.predicted_validation_rms.max()):.3f} um RMS")
    return wall


def step_monte_carlo(tmp, workers):
    print("\n== 4. monte_carlo.yaml: one machine, 200 noise draws ==")
    ds, wall = run("monte_carlo.yaml", tmp / "mc.nc", "--workers", workers)
    spread = ds.parameter_error.std("seed", ddof=1)
    reported = ds.std_error.mean("seed")
    ratio = (spread / reported).values
    print(f"{wall:.1f} s; empirical std / reported std error: "
          + " ".join(f"{p}={r:.3f}" for p, r in zip(ds.parameter.values, ratio)))
    worst = float(np.abs(ratio - 1).max())
    print(f"worst |ratio - 1| = {worst:.3f} (limit 0.15)")
    return worst


def step_accuracy_and_effect(tmp, workers, effect):
    print("\n== 5. accuracy.yaml (benchmarks/accuracy.py as a study) ==")
    ds, wall = run("accuracy.yaml", tmp / "accuracy.nc", "--in-process")
    for k in ds.case.values:
        c = ds.sel(case=k)
        print(f"  machine {k}: max |d - d_true|/SE {float(c.parameter_error_max_over_sigma):.2f}, "
              f"positioning RMS {float(c.validation_rms):.3f} um (max {float(c.validation_max):.3f}), "
              f"predicted {float(c.predicted_validation_rms):.3f} um")
    if not effect:
        return
    print("\n== 5b. effect_study.yaml: the weak-subspace stage, 12 machines x 3 rules ==")
    ds, wall = run("effect_study.yaml", tmp / "effect.nc", "--workers", workers)
    change = ds.validation_max - ds.validation_max_gauss_newton
    print(f"{wall:.1f} s; errors {ds.attrs['n_errors']}; change of the held-out max error against plain "
          f"Gauss-Newton [um] (negative = better):")
    for rule in ds.rule.values:
        d = change.sel(rule=rule).values
        print(f"  {rule:>6}: mean {np.nanmean(d):+.2f}, min {np.nanmin(d):+.2f}, max {np.nanmax(d):+.2f}, "
              f"better/worse/unchanged {int((d < 0).sum())}/{int((d > 0).sum())}/{int((d == 0).sum())}")
    gn = ds.validation_max_gauss_newton.isel(rule=0).values
    print(f"  plain Gauss-Newton held-out max {gn.min():.2f}-{gn.max():.2f} um (mean {gn.mean():.2f})")


def step_scheduler(tmp, reference_small):
    print("\n== 6. a running scheduler (dask scheduler + dask worker on 127.0.0.1) ==")
    port = 8700 + os.getpid() % 200
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    started = []
    try:
        started.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host",
                                         "127.0.0.1", "--port", str(port), "--no-dashboard"], env=env,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(3)
        started.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker",
                                         f"tcp://127.0.0.1:{port}", "--nthreads", "1", "--nworkers", "2",
                                         "--no-dashboard", "--host", "127.0.0.1"], env=env,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(5)
        ds, wall = run("accuracy.yaml", tmp / "scheduler.nc", "--scheduler", f"tcp://127.0.0.1:{port}")
        same = identical(ds, reference_small)
        print(f"accuracy.yaml through --scheduler tcp://127.0.0.1:{port}: {wall:.1f} s; identical to "
              f"in-process: {same}")
        return same
    finally:
        for p in reversed(started):
            p.terminate()
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def step_bad_input(tmp):
    print("\n== 7. bad input ==")
    base = (STUDIES / "accuracy.yaml").read_text()
    cases = {
        "unknown axis key": base.replace("simulate.seed: [101", "simulate.sede: [101"),
        "too many cases": base.replace("axes:\n", "axes:\n  simulate.count: {range: [1, 1001]}\n"
                                                  "  solver.max_iterations: {range: [1, 101]}\n"),
    }
    ok = True
    shutil.copyfile(STUDIES / "trijoint_pipeline.yaml", tmp / "trijoint_pipeline.yaml")
    for label, text in cases.items():
        path = tmp / "bad.yaml"
        path.write_text(text)
        proc, wall = mechcal_cli("study", path, "-o", tmp / "bad.nc", "--in-process")
        lines = proc.stderr.strip().splitlines()
        ok &= proc.returncode == 2 and len(lines) == 1
        print(f"  {label}: exit {proc.returncode}, {wall:.1f} s: {lines[0] if lines else ''}")
    proc, wall = mechcal_cli("study", STUDIES / "accuracy.yaml", "-o", tmp / "bad.nc", "--scheduler",
                             "tcp://127.0.0.1:9")
    lines = proc.stderr.strip().splitlines()
    ok &= proc.returncode == 2 and len(lines) == 1 and wall < 30
    print(f"  a scheduler that does not answer: exit {proc.returncode}, {wall:.1f} s (Python and mechcal "
          f"start-up included): {lines[0] if lines else ''}")
    return ok


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-effect", action="store_true", help="leave out the effect study (36 GA runs)")
    ap.add_argument("--skip-scheduler", action="store_true", help="leave out the external scheduler")
    ap.add_argument("--keep", help="keep the datasets in this folder (default: a temporary one)")
    args = ap.parse_args(argv)
    print(f"study_demo: mechcal at {git_state(str(ROOT))}; {os.cpu_count()} CPUs")
    tmp = Path(args.keep or tempfile.mkdtemp(prefix="mechcal-study-demo-"))
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        same, reference = step_cluster_vs_in_process(tmp, args.workers)
        resumed = step_kill_and_resume(tmp, args.workers, reference)
        map_time = step_map(tmp, args.workers)
        worst = step_monte_carlo(tmp, args.workers)
        step_accuracy_and_effect(tmp, args.workers, not args.skip_effect)
        sched = None
        if not args.skip_scheduler:
            small = xr.load_dataset(tmp / "accuracy.nc", engine="h5netcdf")
            sched = step_scheduler(tmp, small)
        bad = step_bad_input(tmp)
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    print(f"\nHEADLINE: 200-case study identical on LocalCluster and in-process: {same}; killed and "
          f"resumed without redoing cases: {resumed}; 400-design calibrability map in {map_time:.1f} s; "
          f"Monte Carlo worst |std ratio - 1| {worst:.3f} (<= 0.15); --scheduler identical: {sched}; "
          f"bad input one line, exit 2: {bad}")


if __name__ == "__main__":
    main()

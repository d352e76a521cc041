"""Benchmark: ``mechcal command`` on 10^5 Trijoint targets, end to end (the real CLI, start-up included).

Setup (not timed): the example pipeline is run once (``mechcal run
examples/trijoint_900h/pipeline.yaml``) into a temporary directory, and a
targets file of ``--targets`` random points over the pin plate is written
(``# units: length=mm``, ``pose,xV,yV``).

Each repetition then runs, interleaved in fresh subprocesses:

* baseline: ``mechcal --version`` (the interpreter and mechcal's light
  start-up);
* ``mechcal command RESULTS TARGETS -o COMMANDS`` (read results.nc with h5py,
  rebuild the calibrated Trijoint, read the targets with the columnar reader,
  vectorised inverse kinematics, the predicted error from the covariance,
  the hull test, write the CSV atomically).

Both run with Python's bytecode cache on (``PYTHONDONTWRITEBYTECODE`` unset,
``PYTHONPYCACHEPREFIX`` a temporary folder), as in an installed mechcal.
Printed: min and median of each, the ratio of medians, and the largest
imports of one more command run under ``-X importtime`` (where the start-up
goes).

**Target:** ``mechcal command`` on 10^5 targets <= 2 s (minimum of 3 runs).

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_command.py [--repeat 5] [--targets 100000]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from _common import blas_threads, git_state

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
TARGET_SECONDS = 2.0


def env():
    e = dict(os.environ)
    e["PYTHONPATH"] = ROOT + (os.pathsep + e["PYTHONPATH"] if e.get("PYTHONPATH") else "")
    e.setdefault("MECHCAL_CACHE_DIR", os.path.join(tempfile.gettempdir(), "mechcal_bench_cache"))
    # Bytecode cached as in an installed mechcal (PYTHONDONTWRITEBYTECODE would compile every module
    # on every start), kept out of the source tree.
    e.pop("PYTHONDONTWRITEBYTECODE", None)
    e["PYTHONPYCACHEPREFIX"] = os.path.join(tempfile.gettempdir(), "mechcal_bench_pycache")
    return e


def mechcal(*args, extra=()):
    cmd = [sys.executable, *extra, "-m", "mechcal.cli", *map(str, args)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env())
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout + proc.stderr)
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}")
    return dt, proc


def write_targets(path, n, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform([-550.0, -450.0], [550.0, 450.0], (n, 2))
    with open(path, "w", encoding="utf-8") as f:
        f.write("# units: length=mm\npose,xV,yV\n")
        np.savetxt(f, np.column_stack([np.arange(n), xy]), fmt=["%d", "%.17g", "%.17g"], delimiter=",")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--targets", type=int, default=100_000)
    args = ap.parse_args()
    print(f"mechcal {git_state(ROOT)}; BLAS threads: {blas_threads()}")
    with tempfile.TemporaryDirectory() as tmp:
        res, targets, out = (os.path.join(tmp, n) for n in ("results", "targets.csv", "commands.csv"))
        mechcal("run", os.path.join(ROOT, "examples", "trijoint_900h", "pipeline.yaml"), "-o", res, "-q")
        write_targets(targets, args.targets)
        mechcal("command", res, targets, "-o", out)          # warm the caches once
        base, cmd = [], []
        for _ in range(args.repeat):
            base.append(mechcal("--version")[0])
            cmd.append(mechcal("command", res, targets, "-o", out)[0])
        with open(out, encoding="utf-8") as f:
            rows = sum(1 for line in f if line[:1].isdigit())
        assert rows == args.targets, f"{rows} commands written for {args.targets} targets"
        _, proc = mechcal("command", res, targets, "-o", out, extra=("-X", "importtime"))
    base, cmd = np.array(base), np.array(cmd)
    print(f"{'run':<34} {'min s':>8} {'median s':>9}")
    print(f"{'mechcal --version (start-up)':<34} {base.min():8.3f} {np.median(base):9.3f}")
    print(f"{f'mechcal command, {args.targets} targets':<34} {cmd.min():8.3f} {np.median(cmd):9.3f}")
    print(f"ratio of medians command / --version: {np.median(cmd) / np.median(base):.2f}")
    heavy = []
    for line in proc.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[1].strip().isdigit():
            heavy.append((int(parts[1]), parts[2].rstrip()))
    top = sorted((h for h in heavy if not h[1].startswith("    ")), reverse=True)[:8]
    print("largest imports (cumulative, top level): "
          + "; ".join(f"{name.strip()} {us / 1e6:.2f} s" for us, name in top))
    ok = cmd.min() <= TARGET_SECONDS
    print(f"HEADLINE: mechcal command on {args.targets} Trijoint targets: min {cmd.min():.2f} s "
          f"(target <= {TARGET_SECONDS:g} s: {'met' if ok else 'NOT met'}), start-up (--version) "
          f"min {base.min():.2f} s in the same run")


if __name__ == "__main__":
    main()

"""Benchmark: reading a 10^6-row Trijoint CSV, the columnar reader against the old one.

The script writes a CSV of ``--rows`` plausible Trijoint 900H poses (columns
pose, s12, s15, xV, yV; s12 in [147, 1672], s15 in [149, 1358], xV in
[-550, 550], yV in [-450, 450] mm, six decimals, a ``# units:`` comment;
about 50 MB for 10^6 rows) in a temporary folder.  Then, ``--repeat`` times
and interleaved, each in a fresh subprocess that imports mechcal and loads the
mechanism with ``mechcal.load_mechanism("trijoint_900h")``:

* ``baseline``: nothing more (the RSS of import + load_mechanism);
* ``new``: ``mechcal.io.measurements.read_measurements`` (pyarrow);
* ``legacy``: the reader of commit 3607c0d (csv module + numpy), copied
  below as :func:`legacy_read`.

Each child reports the wall time of the read alone and the peak RSS of the
whole process (``resource.getrusage(RUSAGE_SELF).ru_maxrss``), plus a hash of
the arrays read, so that the two readers are seen to agree.  The file is
written by a child too: on Linux a child's ``ru_maxrss`` starts at its
parent's peak, so the parent stays small.  The table gives
min and median of each, and the ratios legacy / new.

Targets: new read <= 1 s and peak RSS <= 300 MB for 10^6 rows.

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_read.py [--rows 1000000] [--repeat 3] [--no-legacy]
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from _common import git_state

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


# --------------------------------------------------------------------------- the old reader (HEAD 3607c0d)
def legacy_read(path, mechanism, units=None):
    """``read_measurements`` for CSV as it was before the columnar reader (for comparison only)."""
    from pathlib import Path

    from mechcal.core.data import Measurements, channel_factors
    from mechcal.errors import UserError

    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise UserError("file not found", where)
    raw = path.read_bytes()
    columns, file_units, lines = _legacy_read_csv(raw, where, mechanism)
    length, angle = _legacy_resolve_units(file_units, units, where, mechanism)
    S = np.column_stack([columns[n] for n in mechanism.input_names]) if mechanism.input_names \
        else np.zeros((len(lines), 0))
    V = np.column_stack([columns[n] for n in mechanism.output_names]) if mechanism.output_names \
        else np.zeros((len(lines), 0))
    S = S * channel_factors(mechanism.input_kinds, mechanism, length, angle)
    V = V * channel_factors(mechanism.output_kinds, mechanism, length, angle)
    pose = columns.get("pose")
    pose = np.arange(len(S)) if pose is None else pose.astype(int)
    if len(np.unique(pose)) != len(pose):
        dup = pose[np.flatnonzero(np.diff(np.sort(pose)) == 0)[0]]
        raise UserError(f"pose label {int(dup)} appears more than once", f"{where}: column 'pose'")
    return Measurements(S, V, pose, length, angle, where, hashlib.sha256(raw).hexdigest(),
                        columns.get("line"))


def _legacy_resolve_units(file_units, units, where, mechanism):
    from mechcal.core import units as _units
    from mechcal.errors import UserError

    given = dict(units or {})
    for kind in given:
        if kind not in _units.KINDS:
            raise UserError(f"unknown unit kind {kind!r} (use length, angle)", where)
    out = {}
    kinds_needed = set(mechanism.input_kinds + mechanism.output_kinds)
    for kind in ("length", "angle"):
        f_u, g_u = file_units.get(kind), given.get(kind)
        if f_u and g_u and f_u != g_u:
            raise UserError(f"the file declares {kind} unit {f_u!r} but the pipeline says {g_u!r}", where)
        u = f_u or g_u
        if u is None and kind in kinds_needed:
            raise UserError(f"{kind} unit not declared: add '# units: length=mm, angle=rad' to the "
                            f"file or give units in the pipeline", where)
        out[kind] = _units.check_unit(u, kind, where) if u else (
            mechanism.length_unit if kind == "length" else mechanism.angle_unit)
    return out["length"], out["angle"]


def _legacy_read_csv(raw: bytes, where: str, mechanism):
    import difflib

    from mechcal.core import units as _units
    from mechcal.errors import UserError

    units_comment = re.compile(r"^#\s*units\s*:\s*(.*)$", re.IGNORECASE)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise UserError("not a UTF-8 text file", where) from None
    file_units, body, line_numbers = {}, [], []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            m = units_comment.match(stripped)
            if m:
                for item in re.split(r"[,\s]+", m.group(1).strip()):
                    if not item:
                        continue
                    kind, _, unit = item.partition("=")
                    if kind not in _units.KINDS or not unit:
                        raise UserError(f"units comment: expected kind=unit, got {item!r}",
                                        f"{where}: line {lineno}")
                    file_units[kind] = _units.check_unit(unit, kind, f"{where}: line {lineno}")
            continue
        body.append(line)
        line_numbers.append(lineno)
    if not body:
        raise UserError("no header row and no data", where)
    rows = list(csv.reader(io.StringIO("\n".join(body))))
    header = [h.strip() for h in rows[0]]
    data_rows, data_lines = rows[1:], line_numbers[1:]
    known = set(mechanism.input_names + mechanism.output_names + ("pose", "line"))
    for h in header:
        if h not in known:
            lower = {k.lower(): k for k in known}
            close = difflib.get_close_matches(h.lower(), sorted(lower), n=1)
            hint = f" (did you mean {lower[close[0]]!r}?)" if close else ""
            expected = ", ".join(mechanism.input_names + mechanism.output_names)
            raise UserError(f"unknown column {h!r}{hint}; expected {expected}",
                            f"{where}: line {line_numbers[0]}")
    if len(set(header)) != len(header):
        raise UserError("a column name appears twice in the header", f"{where}: line {line_numbers[0]}")
    missing = [n for n in mechanism.input_names + mechanism.output_names if n not in header]
    if missing:
        raise UserError(f"missing column(s) {', '.join(repr(n) for n in missing)}", where)
    if not data_rows:
        raise UserError("no data rows after the header", where)
    for row, lineno in zip(data_rows, data_lines):
        if len(row) != len(header):
            raise UserError(f"{len(row)} cells, but the header has {len(header)}", f"{where}: line {lineno}")
    cells = np.array(data_rows, dtype=str)
    columns = {}
    for k, name in enumerate(header):
        col = np.char.strip(cells[:, k])
        if name == "line":
            columns[name] = col
            continue
        try:
            values = col.astype(float)
        except ValueError:
            for i, c in enumerate(col):
                try:
                    float(c)
                except ValueError:
                    raise UserError(f"column {name!r}: {str(c)!r} is not a number",
                                    f"{where}: line {data_lines[i]}") from None
            raise
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise UserError(f"column {name!r}: {str(col[i])!r} is not a finite number",
                            f"{where}: line {data_lines[i]}")
        if name == "pose" and (values != np.round(values)).any():
            i = int(np.flatnonzero(values != np.round(values))[0])
            raise UserError(f"column 'pose': {str(col[i])!r} is not an integer label",
                            f"{where}: line {data_lines[i]}")
        columns[name] = values
    return columns, file_units, data_lines


# --------------------------------------------------------------------------- the children
def child(kind: str, path: str) -> dict:
    import resource

    import mechcal

    mech = mechcal.load_mechanism("trijoint_900h")
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    out = {"base_mb": base / 1024}
    if kind != "baseline":
        from mechcal.io.measurements import read_measurements

        reader = read_measurements if kind == "new" else legacy_read
        t0 = time.perf_counter()
        data = reader(path, mech)
        out["time"] = time.perf_counter() - t0
        h = hashlib.sha256()
        for a in (data.S, data.V, data.pose.astype(np.int64)):
            h.update(np.ascontiguousarray(a).tobytes())
        out.update(n=int(data.n), arrays=h.hexdigest()[:16], sha256=data.sha256[:16])
    out["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    with open("/proc/self/status") as f:     # the high-water mark of this process's own memory
        out["hwm_mb"] = next((int(line.split()[1]) / 1024 for line in f if line.startswith("VmHWM")), None)
    return out


def run_child(kind: str, path: str, *extra) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cmd = [sys.executable, os.path.abspath(__file__), "--child", kind, "--data", path, *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"child {kind!r} failed with status {proc.returncode}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def write_csv(path: str, rows: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    table = np.column_stack([np.arange(rows), rng.uniform(147, 1672, rows), rng.uniform(149, 1358, rows),
                             rng.uniform(-550, 550, rows), rng.uniform(-450, 450, rows)])
    with open(path, "w", encoding="utf-8") as f:
        f.write("# synthetic Trijoint 900H measurements (bench_read.py)\n# units: length=mm, angle=rad\n")
        f.write("pose,s12,s15,xV,yV\n")
        np.savetxt(f, table, fmt=["%d", "%.6f", "%.6f", "%.6f", "%.6f"], delimiter=",")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-legacy", action="store_true", help="skip the old reader (about 10 s a run)")
    ap.add_argument("--child", choices=("write", "baseline", "new", "legacy"), help=argparse.SUPPRESS)
    ap.add_argument("--data", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child == "write":
        write_csv(args.data, args.rows)
        print(json.dumps({}))
        return
    if args.child:
        print(json.dumps(child(args.child, args.data)))
        return

    print(f"mechcal {git_state(ROOT)}; python {sys.version.split()[0]}; {os.cpu_count()} CPUs")
    kinds = ["baseline", "new"] + ([] if args.no_legacy else ["legacy"])
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "big.csv")
        t0 = time.perf_counter()
        # In a child: on Linux a child's ru_maxrss starts at its parent's peak (kept over exec),
        # so the parent must stay small.
        run_child("write", path, "--rows", str(args.rows))
        size = os.path.getsize(path) / 1e6
        print(f"wrote {args.rows} rows, {size:.1f} MB in {time.perf_counter() - t0:.1f} s")
        results = {k: [] for k in kinds}
        for rep in range(args.repeat):
            for kind in kinds[rep % len(kinds):] + kinds[:rep % len(kinds)]:    # rotating order
                results[kind].append(run_child(kind, path))

    def stat(kind, key):
        values = [r[key] for r in results[kind]]
        return min(values), statistics.median(values)

    print(f"\n{'reader':<10}{'time min':>10}{'median':>9}{'peak RSS min':>15}{'median':>9}   rows, arrays")
    for kind in kinds:
        m = stat(kind, "peak_mb")
        if kind == "baseline":
            print(f"{kind:<10}{'-':>10}{'-':>9}{m[0]:>12.0f} MB{m[1]:>6.0f} MB   (import + load_mechanism)")
            continue
        t, first = stat(kind, "time"), results[kind][0]
        print(f"{kind:<10}{t[0]:>9.3f}s{t[1]:>8.3f}s{m[0]:>12.0f} MB{m[1]:>6.0f} MB   "
              f"{first['n']}, {first['arrays']}")
    base = stat("baseline", "peak_mb")[1]
    new_t, new_m = stat("new", "time")[1], stat("new", "peak_mb")[1]
    if "legacy" in results:
        old_t, old_m = stat("legacy", "time")[1], stat("legacy", "peak_mb")[1]
        same = results["legacy"][0]["arrays"] == results["new"][0]["arrays"]
        print(f"\nlegacy / new (medians): time {old_t / new_t:.1f}x, peak RSS {old_m / new_m:.1f}x, "
              f"RSS above the baseline {(old_m - base) / max(new_m - base, 1e-9):.1f}x; "
              f"same arrays: {'yes' if same else 'NO'}")
    hwm = statistics.median(r["hwm_mb"] or 0 for r in results["new"])
    print(f"(peak RSS: ru_maxrss; VmHWM of the new reader's children, median: {hwm:.0f} MB)")
    ok_t, ok_m = new_t <= 1.0, new_m <= 300
    print(f"HEADLINE: {args.rows} rows read in {new_t:.3f} s (target <= 1 s: {'yes' if ok_t else 'NO'}), "
          f"peak RSS {new_m:.0f} MB (target <= 300 MB: {'yes' if ok_m else 'NO'}; "
          f"import + load_mechanism {base:.0f} MB)")


if __name__ == "__main__":
    main()

"""Compare two results.nc files variable by variable (provenance attributes excluded).

    python benchmarks/compare_results.py OLD/results.nc NEW/results.nc [--rtol R] [--per-variable] [--new-ok]

Prints, for every data variable and coordinate of either file, the largest
relative difference (NaN where both are NaN counts as equal) and exits 1 if any
exceeds ``rtol`` or a variable is missing from one of them.  Attributes are
not compared: they carry versions, paths and hashes.

``--per-variable``: the difference relative to the variable's largest value,
``max|a - b| <= rtol max|a|`` (elementwise relative differences of values near
zero are rounding); ``--new-ok``: variables only in NEW (an addition to the
format) are listed but do not fail.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import xarray as xr


def max_relative(a, b, per_variable=False) -> float:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return float("inf")
    if a.dtype.kind not in "fiub":
        return 0.0 if np.array_equal(a, b) else float("inf")
    a, b = a.astype(float), b.astype(float)
    both_nan = np.isnan(a) & np.isnan(b)
    diff = np.where(both_nan, 0.0, np.abs(a - b))
    scale = np.maximum(np.abs(a), np.abs(b))
    if per_variable:
        scale = np.full(scale.shape, np.nanmax(np.abs(a), initial=0.0))
    scale = np.where(scale > 0, scale, 1.0)
    rel = np.where(both_nan, 0.0, diff / scale)
    return float(np.nanmax(rel, initial=0.0)) if not np.isnan(rel).any() else float("inf")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--rtol", type=float, default=1e-12)
    ap.add_argument("--per-variable", action="store_true",
                    help="differences relative to the variable's largest value")
    ap.add_argument("--new-ok", action="store_true", help="variables only in NEW do not fail")
    args = ap.parse_args(argv)
    with xr.open_dataset(args.old) as old, xr.open_dataset(args.new) as new:
        old, new = old.load(), new.load()
    names = sorted(set(old.variables) | set(new.variables))
    worst, bad, added = 0.0, [], []
    for name in names:
        if name not in old.variables or name not in new.variables:
            if args.new_ok and name in new.variables:
                added.append(name)
            else:
                bad.append(f"{name}: only in {'new' if name in new.variables else 'old'}")
            continue
        rel = max_relative(old[name].values, new[name].values, args.per_variable)
        worst = max(worst, rel)
        if rel > args.rtol:
            bad.append(f"{name}: max relative difference {rel:.3g}")
    print(f"{len(names)} variables and coordinates compared; largest relative difference {worst:.3g} "
          f"(limit {args.rtol:g}); attributes not compared")
    for line in bad:
        print("  " + line)
    if added:
        print(f"  new variables (allowed): {', '.join(added)}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

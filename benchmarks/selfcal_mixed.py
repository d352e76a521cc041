"""Benchmark: mixed calibration of the hexapod: self-measured poses plus a few externally measured ones.

The 7-leg hexapod, one simulated machine per ``--machines`` seed.  Self poses:
``--self-poses`` (150), legs only (1 um).  External poses: the full platform
pose measured (1 um in x, y, z, 5 urad in each angle, besides the legs' 1 um),
``sigma`` given accordingly.  Compared:

* self alone: rank, null space (the 12 gauge motions); its frames are
  arbitrary, so its held-out error is judged after the best rigid alignment to
  the true frames (as in benchmarks/selfcal_tilt.py);
* the 12 external poses alone (``free='identifiable'`` if not full rank);
* mixed: 150 self + 12 external;

and, for the figure, 0, 3, 6, 12, 24 external poses added to the 150 self
poses (and the external ones alone).  External and mixed calibrations are in
the instrument's frames, the true ones: their held-out error is measured
directly in the base frame (and, for comparison, after the alignment too).
Held-out error: the true machine commanded by the model's inverse kinematics
at ``--held-out`` (200) target poses of the same workspace.

Workspaces: tilts ±0.3 rad (x, y ±100 mm, z 650-800 mm), and the design's
default tilt range ±0.1 rad (x, y ±100, z 620-780 mm) as a second line.

The figure (``--figure``, default benchmarks/out/selfcal_mixed.png): held-out
RMS position error vs number of external poses added to the 150 self poses.

Run from the repository root::

    python benchmarks/selfcal_mixed.py [--quick] [--machines 5] [--figure PATH]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace

import numpy as np
from selfcal_common import (
    HERE,
    LEG_SIGMA,
    SIGMA,
    align,
    best_frames,
    error_stats,
    header,
    hexapod7,
    mechcal,
    poses,
    positioning_error,
    quiet,
    self_data,
)

from mechcal.errors import UserError

POS_SIGMA, ANG_SIGMA = 1e-3, 5e-6          # mm, rad: the external instrument
WORKSPACES = {"tilt ±0.3": (0.3, 100.0, (650.0, 800.0)), "tilt ±0.1 (design)": (0.1, 100.0, (620.0, 780.0))}


def external(mech, n, tilt, xy, z, k, seed):
    """``n`` externally measured poses of machine ``k`` (labels from 10 000, own noise per channel)."""
    targets = poses(n, tilt, seed, xy, z)
    sim = mechcal.simulate(mech, targets, encoder_noise=LEG_SIGMA, machine_seed=k + 1, seed=seed + 1)
    rng = np.random.default_rng([seed, 7])
    noise = rng.normal(size=targets.shape) * np.array([POS_SIGMA] * 3 + [ANG_SIGMA] * 3)
    data = replace(sim.data, V=targets + noise, pose=sim.data.pose + 10_000)
    return data, sim.d_true


def judge(mech, d, d_true, Vc, Vf, frames):
    """``(direct stats or None, joint-aligned stats, best-frames stats)`` of ``d`` on held-out poses."""
    direct = error_stats(*positioning_error(mech, d, d_true, Vc)) if frames else None
    d_al, _, _ = align(d, d_true)
    best = best_frames(mech, d_al, d_true, Vf)
    return (direct, error_stats(*positioning_error(mech, d_al, d_true, Vc)),
            error_stats(*positioning_error(mech, best, d_true, Vc)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="2 machines, counts 0, 3, 12, one workspace")
    ap.add_argument("--machines", type=int, default=None)
    ap.add_argument("--self-poses", type=int, default=150)
    ap.add_argument("--held-out", type=int, default=None)
    ap.add_argument("--figure", default=os.path.join(HERE, "out", "selfcal_mixed.png"))
    args = ap.parse_args(argv)
    machines = args.machines or (2 if args.quick else 5)
    n_held = args.held_out or (100 if args.quick else 200)
    counts = [0, 3, 12] if args.quick else [0, 3, 6, 12, 24]
    workspaces = dict(list(WORKSPACES.items())[:1]) if args.quick else WORKSPACES
    n_self = args.self_poses

    header("selfcal_mixed: hexapod (7 legs): self poses + externally measured poses")
    mech = hexapod7()
    sigma_ext = {**SIGMA, **dict.fromkeys(("x", "y", "z"), POS_SIGMA),
                 **dict.fromkeys(("phi_x", "phi_y", "phi_z"), ANG_SIGMA)}
    print(f"{n_self} self poses (legs only, 1 um); external poses: full pose measured, "
          f"{POS_SIGMA * 1e3:g} um and {ANG_SIGMA * 1e6:g} urad (+ legs 1 um); {machines} machines; "
          f"{n_held} held-out poses")
    t0 = time.perf_counter()
    # results[ws][config][count] = list over machines of dicts
    results = {}
    for ws, (tilt, xy, z) in workspaces.items():
        res = results[ws] = {"mixed": {c: [] for c in counts}, "external": {c: [] for c in counts if c}}
        for k in range(machines):
            seed = 1000 * k + int(100 * tilt)
            sim = mechcal.simulate(mech, poses(n_self, tilt, seed, xy, z), encoder_noise=LEG_SIGMA,
                                   machine_seed=k + 1, seed=seed + 1)
            d_true = sim.d_true
            self_d = self_data(sim, mech)
            Vc = poses(n_held, tilt, seed + 2, xy, z)
            Vf = poses(100, tilt, seed + 4, xy, z)           # for the best-frames fit (not judged on)
            ext_all, d_true2 = external(mech, max(counts), tilt, xy, z, k, seed + 3)
            assert np.array_equal(d_true, d_true2)
            nom, nom_al, nom_best = judge(mech, mech.nominal, d_true, Vc, Vf, frames=True)
            for c in counts:
                ext = ext_all.subset(np.arange(c)) if c else None
                data = self_d if not c else [ext, self_d]
                r = quiet(mechcal.calibrate, mech, data, sigma=sigma_ext if c else SIGMA)
                direct, aligned, best = judge(mech, r.d, d_true, Vc, Vf, frames=bool(c))
                res["mixed"][c].append(dict(rank=r.rank, null=len(r.null_space), verdict=r.verdict.code,
                                            direct=direct, aligned=aligned, best=best, nom=nom, nom_al=nom_al,
                                            nom_best=nom_best, identifiable=False))
                if c:
                    try:
                        r = quiet(mechcal.calibrate, mech, ext, sigma=sigma_ext)
                        rank_all, null_all = r.rank, len(r.null_space)
                    except UserError:          # fewer equations than parameters
                        r, rank_all, null_all = None, "-", "-"
                    ident = r is None or r.rank < len(mech.parameter_names)
                    if ident:
                        r = quiet(mechcal.calibrate, mech, ext, sigma=sigma_ext, free="identifiable")
                        if r is not None and rank_all == "-":
                            rank_all = f"{r.rank}*"
                    direct, aligned, best = judge(mech, r.d, d_true, Vc, Vf, frames=True)
                    res["external"][c].append(dict(rank=rank_all, null=null_all, verdict=r.verdict.code,
                                                   direct=direct, aligned=aligned, best=best, nom=nom,
                                                   nom_al=nom_al, nom_best=nom_best, identifiable=ident))
                sys.stderr.write(f"\r  {ws}: machine {k + 1}/{machines}, {c} external "
                                 f"({time.perf_counter() - t0:.0f} s)  ")
    sys.stderr.write("\n")
    sys.stdout.flush()

    def med(rows, key, i=0):
        vals = [r[key][i] for r in rows if r[key] is not None]
        return float(np.median(vals)) if vals else float("nan")

    for ws in results:
        res = results[ws]
        print(f"\n{ws}: medians over {machines} machines; held-out error of the true machine commanded by "
              f"the model (um, urad)")
        print(f"  {'configuration':<40} {'rank':>5} {'null':>4}  {'verdicts':<16} | {'direct: pos rms':>15} "
              f"{'max':>6} {'rot rms':>8} | {'joint-aligned':>13} {'max':>6} {'rot':>7} | "
              f"{'best frames':>11} {'max':>6} {'rot':>7}")

        def line(label, rows):
            ranks = sorted({r["rank"] for r in rows})
            nulls = sorted({r["null"] for r in rows})
            verdicts = ",".join(sorted({r["verdict"] for r in rows}))
            d = (f"{med(rows, 'direct', 0):15.1f} {med(rows, 'direct', 1):6.0f} {med(rows, 'direct', 2):8.1f}"
                 if rows[0]["direct"] is not None else f"{'(frames arbitrary)':<31}")
            print(f"  {label:<40} {'/'.join(map(str, ranks)):>5} {'/'.join(map(str, nulls)):>4}  "
                  f"{verdicts:<16} | {d} | {med(rows, 'aligned', 0):13.1f} {med(rows, 'aligned', 1):6.0f} "
                  f"{med(rows, 'aligned', 2):7.1f} | {med(rows, 'best', 0):11.1f} "
                  f"{med(rows, 'best', 1):6.0f} {med(rows, 'best', 2):7.1f}")

        rows0 = res["mixed"][0]
        nominal = [dict(rank="-", null="-", verdict="-", direct=r["nom"], aligned=r["nom_al"],
                        best=r["nom_best"]) for r in rows0]
        line("nominal design", nominal)
        line(f"self alone ({n_self})", rows0)
        for c in counts[1:]:
            ext = res["external"][c]
            tag = " (free: identifiable)" if any(r["identifiable"] for r in ext) else ""
            line(f"{c} external alone{tag}", ext)
            line(f"mixed: {n_self} self + {c} external", res["mixed"][c])
        print("  (rank/null of 'external alone': with all 49 free, '-' where there are fewer equations "
              "than parameters and\n   N* the rank of the identifiable subset; the error: of the "
              "identifiable fit if rank-deficient)")

    # ------------------------------------------------------------------ figure
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    colors = ["C0", "C1", "C2", "C3"]
    for (ws, res), col in zip(results.items(), colors):
        xs = counts
        ys = [med(res["mixed"][c], "direct" if c else "aligned") for c in counts]
        lo = [np.min([r["direct" if c else "aligned"][0] for r in res["mixed"][c]]) for c in counts]
        hi = [np.max([r["direct" if c else "aligned"][0] for r in res["mixed"][c]]) for c in counts]
        ax.errorbar(xs, ys, yerr=[np.subtract(ys, lo), np.subtract(hi, ys)], color=col, marker="o",
                    capsize=3, label=f"{n_self} self + n external ({ws})")
        xe = counts[1:]
        ye = [med(res["external"][c], "direct") for c in xe]
        ax.plot(xe, ye, color=col, ls="--", marker="s", mfc="none", label=f"n external alone ({ws})")
        ax.plot([0], [med(res["mixed"][0], "best")], color=col, marker="*", ms=11, ls="none",
                label=f"self alone, best frames (fitted to truth: optimistic) ({ws})")
        ax.axhline(med(res["mixed"][0], "nom"), color=col, ls=":", lw=1,
                   label=f"nominal design ({ws})")
    ax.set_yscale("log")
    ax.set_xlabel("external (fully measured) poses n; at n = 0: self alone (o: joint-aligned)")
    ax.set_ylabel("held-out RMS position error (um)")
    ax.set_title(f"Hexapod, 7 legs: mixed calibration (median over {machines} machines, min-max bars)")
    ax.set_xticks(counts)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6.5, loc="upper right", framealpha=0.9)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(args.figure)), exist_ok=True)
    fig.savefig(args.figure, dpi=120)
    print(f"\nfigure: {args.figure}")
    print(f"total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

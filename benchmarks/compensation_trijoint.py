"""Compensation beyond the parametric model on simulated Trijoint 900H machines: held-out accuracy.

For each machine (built-in design, seeded manufacturing errors) with errors the
model lacks (guide bow 6 um, waviness 2 um at 800 mm, i.e. 1.9 and 1.5 periods
over the travels of s12 and s15, a drive error of 1 um at 5 mm pitch; no joint
play):

* calibration: the 99-pin plate with 2 um probing noise, plain Gauss-Newton
  (``mechcal.calibrate``, sigma 2 um), then the compensation stage's core
  (``run_compensation``, ``method: auto``, extended model with
  ``drive_pitch: 5``, everything else default): every choice on 5-fold
  cross-validation of these 99 poses;
* held-out test: a 30 x 30 grid of targets over the plate, commanded through
  each compensated model (``mechcal.stages.compensation.command``) and reached
  by the TRUE machine (its encoders read the commands: the true carriage
  positions solve ``encoder_readings(S) = commanded``; the spindle is then at
  ``forward_unmodelled``): the error is the true position minus the target,
  no measurement noise.

Reported per machine and on average: held-out max and RMS of the plain model,
the residual map, the extended model, the method ``auto`` chose, and a
reference the stage cannot have: a thin-plate spline whose smoothing was
picked by looking at the test grid (oracle).  Then the same machines without
unmodelled errors (the model explains the data): what ``auto`` chose and the
change it makes.

    python benchmarks/compensation_trijoint.py [--machines 12] [--first-seed 1] [--quick] [--markdown]
        [--errors all|guides|drive] [--space outputs|inputs] [--criterion bic|cv] [--max-order 8]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import git_state  # noqa: E402

import mechcal  # noqa: E402
from mechcal.core.compensation import Compensation  # noqa: E402
from mechcal.core.compensation.residual_map import SMOOTHING_GRID, fit_map  # noqa: E402
from mechcal.simulation import UnmodelledErrors, grid, pin_plate  # noqa: E402
from mechcal.stages.compensation import CompensationSettings, command, run_compensation  # noqa: E402
from mechcal.stages.compensation.methods import Setup, map_samples  # noqa: E402

UM = 1e-3                 # mm
SIGMA = 2 * UM
GUIDES = dict(guide_bow=6 * UM, guide_wave=2 * UM, guide_wave_pitch=800.0)
DRIVE = dict(drive_error=1 * UM, drive_pitch=5.0)
ERRORS = {"all": UnmodelledErrors(**GUIDES, **DRIVE), "guides": UnmodelledErrors(**GUIDES),
          "drive": UnmodelledErrors(**DRIVE)}
COLUMNS = ("plain", "residual_map", "extended", "auto", "oracle_map")


def true_reach(mech, sim, S_cmd):
    """Where the true machine goes when its encoders are commanded to ``S_cmd``."""
    S = S_cmd.copy()
    if sim.unmodelled is None:
        return mech.forward(sim.d_true, S)
    for _ in range(30):      # encoder_readings(S) = S - drive(S): a contraction (the drive's slope is tiny)
        step = S_cmd - mech.encoder_readings(S, sim.unmodelled)
        S = S + step
        if np.abs(step).max() < 1e-12:
            break
    return mech.forward_unmodelled(sim.d_true, S, sim.unmodelled)


def held_out(mech, sim, comp, T):
    E = true_reach(mech, sim, command(comp, mech, T)) - T
    return np.abs(E).max() / UM, np.sqrt(np.mean(E**2)) / UM


def oracle_map(mech, sim, result, T, data):
    """The output-space thin-plate spline whose smoothing is best ON THE TEST GRID (not allowed in use)."""
    setup = Setup.of(mech, data, result, {"xV": SIGMA, "yV": SIGMA}, None, 5, 0)
    X, U = map_samples(setup, result.d, data.S, data.V, "outputs")
    best = None
    for s in SMOOTHING_GRID + tuple(np.geomspace(1e-3, 1.0, 13)):
        comp = Compensation("residual_map", result.d, fit_map("outputs", mech.output_names, X, U, s))
        mx, rms = held_out(mech, sim, comp, T)
        if best is None or mx < best[0]:
            best = (mx, rms)
    return best


def run_machine(mech, seed, unmodelled, T, settings, oracle=True):
    sim = mechcal.simulate(mech, pin_plate(mech), noise=SIGMA, machine_seed=seed, seed=1000 + seed,
                           unmodelled=unmodelled)
    sigma = {"xV": SIGMA, "yV": SIGMA}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")      # the plain fit warns about the errors it lacks
        r = mechcal.calibrate(mech, sim.data, sigma=sigma)
    t0 = time.perf_counter()
    res = run_compensation(mech, sim.data, r, settings, sigma=sigma)
    seconds = time.perf_counter() - t0
    o = res.stages["compensation"]
    ext = o.extended_mechanism
    comps = {
        "plain": Compensation("none", r.d),
        "residual_map": Compensation("residual_map", r.d, o.residual_map),
        "extended": Compensation("extended", r.d, None, tuple(ext.parameter_names), o.extended.d, ext.terms),
        "auto": o.compensation,
    }
    row = {k: held_out(mech, sim, c, T) for k, c in comps.items()}
    row["oracle_map"] = oracle_map(mech, sim, r, T, sim.data) if oracle else (np.nan, np.nan)
    row.update(seed=seed, method=o.method, smoothing=o.smoothing, order=o.order, seconds=seconds,
               cv={k: (v.max / UM, v.rms / UM) for k, v in o.cv.items()})
    return row


def print_table(rows, title, markdown):
    print(f"\n{title}")
    head = ["machine", "chosen", "smoothing", "order"] + [f"{c} max / RMS" for c in COLUMNS]
    sep = " | " if markdown else "  "
    if markdown:
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
    else:
        print(sep.join(f"{h:>18}" for h in head))

    def cells(row):
        return [f"{row[c][0]:.2f} / {row[c][1]:.2f}" for c in COLUMNS]

    for row in rows:
        c = [str(row["seed"]), row["method"], f"{row['smoothing']:.3g}", str(row["order"])] + cells(row)
        print(("| " + sep.join(c) + " |") if markdown else sep.join(f"{x:>18}" for x in c))
    mean = {c: (np.mean([r[c][0] for r in rows]), np.mean([r[c][1] for r in rows])) for c in COLUMNS}
    c = ["mean", "", "", ""] + cells(mean)
    print(("| " + sep.join(c) + " |") if markdown else sep.join(f"{x:>18}" for x in c))
    return mean


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machines", type=int, default=12)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="3 machines, a 15 x 15 grid, no oracle")
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--criterion", choices=("cv", "bic"), default="bic")
    ap.add_argument("--max-order", type=int, default=8)
    ap.add_argument("--space", choices=("outputs", "inputs"), default="outputs", help="of the residual map")
    ap.add_argument("--errors", choices=tuple(ERRORS), default="all",
                    help="the unmodelled errors: all, the guides' only, or the drive error only")
    args = ap.parse_args(argv)
    n = 3 if args.quick else args.machines
    seeds = range(args.first_seed, args.first_seed + n)
    mech = mechcal.load_mechanism("trijoint_900h")
    plate = mech.design.extras["pin_plate"]
    T = grid(mech, (15, 15) if args.quick else (30, 30), plate["x"], plate["y"])
    settings = CompensationSettings.model_validate(
        {"extended": {"drive_pitch": 5.0, "criterion": args.criterion, "max_order": args.max_order},
         "residual_map": {"space": args.space}})
    print(f"mechcal {mechcal.__version__}, {git_state(str(Path(__file__).resolve().parents[1]))}")
    what = {"all": "guide bow 6 um, waviness 2 um at 800 mm, drive error 1 um at 5 mm",
            "guides": "guide bow 6 um, waviness 2 um at 800 mm", "drive": "drive error 1 um at 5 mm"}
    print(f"machines {seeds.start}..{seeds.stop - 1}; unmodelled: {what[args.errors]}; 2 um probing noise "
          f"on the 99-pin plate; held-out {len(T)} targets")
    t0 = time.perf_counter()
    rows = [run_machine(mech, s, ERRORS[args.errors], T, settings, oracle=not args.quick) for s in seeds]
    mean = print_table(rows, "With unmodelled errors: held-out max / RMS on the TRUE machine, um",
                       args.markdown)
    clean = [run_machine(mech, s, None, T, settings, oracle=False) for s in seeds]
    clean_mean = print_table(clean, "Model-consistent machines (no unmodelled errors): held-out max / RMS, "
                             "um", args.markdown)
    picks = {m: sum(r["method"] == m for r in rows) for m in ("none", "residual_map", "extended")}
    clean_picks = {m: sum(r["method"] == m for r in clean) for m in ("none", "residual_map", "extended")}
    worst = max(r["auto"][0] - r["plain"][0] for r in clean)
    print(f"\nauto chose {picks} with unmodelled errors, {clean_picks} on model-consistent data")
    seconds = [r["seconds"] for r in rows + clean]
    print(f"compensation stage: {np.mean(seconds):.2f} s per machine (median {np.median(seconds):.2f} s); "
          f"total {time.perf_counter() - t0:.0f} s")
    print(f"HEADLINE: held-out max, mean of {n} machines: plain {mean['plain'][0]:.2f} um, residual map "
          f"{mean['residual_map'][0]:.2f}, extended {mean['extended'][0]:.2f}, auto {mean['auto'][0]:.2f} "
          f"(oracle spline {mean['oracle_map'][0]:.2f}); model-consistent: auto {clean_mean['auto'][0]:.2f} "
          f"vs plain {clean_mean['plain'][0]:.2f} um (largest change {worst:+.2f} um)")


if __name__ == "__main__":
    main()

"""Benchmark: how the hexapod self-calibration's accuracy depends on the orientation range.

The 7-leg hexapod, legs only, 1 um leg noise.  Sweep: pose counts
(``--counts``, 80, 150, 300, 1000) x tilt ranges (``--tilts``, each angle
uniform in ±0.05, ±0.1, ±0.2, ±0.3 rad; x, y in ±100 mm, z 650-800 mm), and one
translation-range variation (300 poses, tilts ±0.1 and ±0.3: x, y ±25 mm,
z 700-737.5 mm, and x, y ±200 mm, z 600-850 mm); ``--machines`` (5) simulated
machines each (machine seed k, its own poses).

Judged gauge-free, on ``--held-out`` (200) held-out target poses of the same
workspace: the calibrated model (minimum-norm gauge, arbitrary frames) is first
brought into the true machine's frames by the best rigid alignment of its joints
(a base-frame rigid motion of all b_i and a platform-frame one of all a_i,
exact, closed form; checked against scipy least_squares on the 12 variables);
the nominal design likewise.  Then the leg commands are the model's inverse
kinematics at the targets, and the true machine's forward kinematics says where
the platform goes.  Printed per cell (medians over the machines): RMS and max
position error (um) and RMS orientation error (urad) of calibrated and nominal,
how many machines the calibrated model positions worse than the nominal, the
weakest direction's bound ``1/sigma_min`` (own units, mm, of the whitened
reduced Jacobian: the standard error along the weakest identifiable
combination), the worst invariant's standard error, the share of the weakest
direction that lies in "both joint circles dilate, leg offsets shift" (gauge
removed), and the predicted RMS position error: of the calibrated model from
``result.covariance`` (gauge removed) propagated through d(pose)/dd at the
held-out poses, and of the nominal from the design's manufacturing-error
prior, so that a user could be warned when the calibration is expected to be
worse than the nominal.  Finally the exponents of the bound (and of the
errors) vs the tilt range, by a log-log fit.

Run from the repository root::

    python benchmarks/selfcal_tilt.py [--quick] [--machines 5] [--counts 80,150,300,1000]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from selfcal_common import (
    BASE_IDX,
    LEG_SIGMA,
    PLAT_IDX,
    SIGMA,
    align,
    align_check,
    best_frames,
    best_frames_operator,
    error_stats,
    gauge_projector,
    header,
    hexapod7,
    joints,
    mechcal,
    pose_sensitivity,
    poses,
    positioning_error,
    predicted_rms,
    prior_covariance,
    quiet,
    self_data,
)

XY, Z = 100.0, (650.0, 800.0)
N_FRAME = 100          # poses the best frames are fitted on (others than the judged ones)
TRANSLATIONS = {"small": (25.0, (700.0, 737.5)), "base": (XY, Z), "large": (200.0, (600.0, 850.0))}


def dilation_basis(mech, d):
    """Directions "base circle dilates", "platform circle dilates", "every l0 shifts" (p, 3)."""
    B, A = joints(d)
    p = len(mech.parameter_names)
    out = np.zeros((p, 3))
    out[BASE_IDX.ravel(), 0] = B.ravel()
    out[PLAT_IDX.ravel(), 1] = A.ravel()
    out[[mech.parameter_names.index(f"l0_{i}") for i in range(1, 8)], 2] = 1.0
    return out


def one_case(mech, n, tilt, k, n_held, xy=XY, z=Z, prior=None):
    """Calibrate machine ``k`` on ``n`` poses of the workspace and judge it on held-out poses."""
    seed = 7919 * k + int(1000 * tilt) + 13 * n + int(xy)
    sim = mechcal.simulate(mech, poses(n, tilt, seed, xy, z), encoder_noise=LEG_SIGMA, machine_seed=k + 1,
                           seed=seed + 1)
    Vc = poses(n_held, tilt, seed + 2, xy, z)
    Vf = poses(N_FRAME, tilt, seed + 3, xy, z)          # for the best-frames fit (not judged on)
    d_true = sim.d_true
    out = {"ok": False}
    try:
        r = quiet(mechcal.calibrate, mech, self_data(sim, mech), sigma=SIGMA)
    except Exception as exc:      # report, do not stop the sweep
        out["error"] = f"calibrate: {type(exc).__name__}: {exc}"[:200]
        return out
    out["verdict"] = r.verdict.code
    out["rank"] = r.rank
    d_al, _, _ = align(r.d, d_true)
    d_nom, _, _ = align(mech.nominal, d_true)
    try:
        out["cal"] = error_stats(*positioning_error(mech, d_al, d_true, Vc))
        out["nom"] = error_stats(*positioning_error(mech, d_nom, d_true, Vc))
        for key, dm in (("cal_best", d_al), ("nom_best", d_nom)):
            out[key] = error_stats(*positioning_error(mech, best_frames(mech, dm, d_true, Vf), d_true, Vc))
    except Exception as exc:
        out["error"] = f"positioning: {type(exc).__name__}: {exc}"[:200]
        return out
    # The weakest identifiable direction, own units (mm) of the whitened reduced Jacobian.
    R = r.history[-1].svd.R
    _, sv, Vt = np.linalg.svd(R)
    rank = r.rank
    out["bound"] = 1e3 / sv[rank - 1]                    # um
    v = np.zeros(len(mech.parameter_names))
    v[r.free] = Vt[rank - 1]
    P = gauge_projector(mech, d_al)
    Q = np.linalg.qr(P @ dilation_basis(mech, r.d))[0]
    out["dilation"] = float(np.linalg.norm(Q.T @ v) / np.linalg.norm(v))
    se = r.invariants.std_error
    out["worst_se"] = 1e3 * float(np.nanmax(se))
    out["worst_inv"] = r.invariants.names[int(np.nanargmax(se))]
    G = pose_sensitivity(mech, d_al, Vc)
    out["pred_cal"] = predicted_rms(G, P @ r.covariance @ P.T)
    out["pred_nom"] = predicted_rms(G, P @ prior @ P.T)
    M = best_frames_operator(mech, d_al, Vf, Vc)
    out["pred_cal_best"] = predicted_rms(M, r.covariance)
    out["pred_nom_best"] = predicted_rms(M, prior)
    out["ok"] = True
    return out


def med(cases, key, i=None):
    vals = [c[key] if i is None else c[key][i] for c in cases if c["ok"]]
    return float(np.median(vals)) if vals else float("nan")


HEAD_A = (f"{'tilt':>5} {'xy':>4} {'poses':>5} | {'joint-aligned:':<14} {'cal rms':>7} {'max':>6} "
          f"{'rot':>7} {'nom rms':>7} {'rot':>7} {'worse':>5} | {'best frames:':<12} {'cal rms':>7} "
          f"{'max':>6} {'rot':>7} {'nom rms':>7} {'rot':>7} {'worse':>5} | notes")
UNITS_A = (f"{'rad':>5} {'mm':>4} {'':>5} | {'':<14} {'um':>7} {'um':>6} {'urad':>7} {'um':>7} {'urad':>7} "
           f"{'of n':>5} | {'':<12} {'um':>7} {'um':>6} {'urad':>7} {'um':>7} {'urad':>7} {'of n':>5} |")
HEAD_B = (f"{'tilt':>5} {'xy':>4} {'poses':>5} | {'predicted rms pos, joint-aligned:':<33} {'cal':>7} "
          f"{'nom':>7} {'meas/pred':>9} | {'best frames:':<12} {'cal':>7} {'nom':>7} {'meas/pred':>9} | "
          f"{'1/smin':>8} {'worst inv se':>12} {'dilat.':>6}")
UNITS_B = (f"{'rad':>5} {'mm':>4} {'':>5} | {'':<33} {'um':>7} {'um':>7} {'cal':>9} | {'':<12} {'um':>7} "
           f"{'um':>7} {'cal':>9} | {'um':>8} {'um':>12} {'share':>6}")


def worse_count(cases, cal, nom):
    ok = [c for c in cases if c["ok"]]
    return f"{sum(c[cal][0] > c[nom][0] for c in ok):2d}/{len(ok):<2d}"


def ratio_med(cases, meas, pred):
    vals = [c[meas][0] / c[pred][0] for c in cases if c["ok"]]
    return float(np.median(vals)) if vals else float("nan")


def row_a(tilt, xy, n, cases):
    notes = []
    bad = [c for c in cases if not c["ok"]]
    if bad:
        notes.append(f"{len(bad)} failed: {bad[0].get('error', '')[:60]}")
    verdicts = [c.get("verdict") for c in cases if c["ok"] and c.get("verdict") != "explains"]
    if verdicts:
        notes.append(f"verdicts {verdicts}")
    def m(key, i):
        return med(cases, key, i)

    return (f"{tilt:5.2f} {xy:4.0f} {n:5d} | {'':<14} {m('cal', 0):7.1f} {m('cal', 1):6.0f} "
            f"{m('cal', 2):7.1f} {m('nom', 0):7.1f} {m('nom', 2):7.1f} "
            f"{worse_count(cases, 'cal', 'nom'):>5} | {'':<12} {m('cal_best', 0):7.1f} "
            f"{m('cal_best', 1):6.0f} {m('cal_best', 2):7.1f} {m('nom_best', 0):7.1f} "
            f"{m('nom_best', 2):7.1f} {worse_count(cases, 'cal_best', 'nom_best'):>5} | "
            f"{'; '.join(notes)}")


def row_b(tilt, xy, n, cases):
    return (f"{tilt:5.2f} {xy:4.0f} {n:5d} | {'':<33} {med(cases, 'pred_cal', 0):7.1f} "
            f"{med(cases, 'pred_nom', 0):7.1f} {ratio_med(cases, 'cal', 'pred_cal'):9.2f} | {'':<12} "
            f"{med(cases, 'pred_cal_best', 0):7.1f} {med(cases, 'pred_nom_best', 0):7.1f} "
            f"{ratio_med(cases, 'cal_best', 'pred_cal_best'):9.2f} | {med(cases, 'bound'):8.1f} "
            f"{med(cases, 'worst_se'):12.1f} {med(cases, 'dilation'):6.2f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="80 and 300 poses, tilts 0.1 and 0.3, 2 machines")
    ap.add_argument("--counts", default=None)
    ap.add_argument("--tilts", default=None)
    ap.add_argument("--machines", type=int, default=None)
    ap.add_argument("--held-out", type=int, default=None)
    args = ap.parse_args(argv)
    counts = [int(x) for x in (args.counts or ("80,300" if args.quick else "80,150,300,1000")).split(",")]
    tilts = [float(x) for x in (args.tilts or ("0.1,0.3" if args.quick else "0.05,0.1,0.2,0.3")).split(",")]
    machines = args.machines or (2 if args.quick else 5)
    n_held = args.held_out or (100 if args.quick else 200)

    header("selfcal_tilt: hexapod (7 legs) self-calibration accuracy vs the orientation range")
    mech = hexapod7()
    prior = prior_covariance(mech)
    print(f"pose counts {counts} x tilts {tilts} rad (each angle uniform in ±tilt), x, y ±{XY:g} mm, "
          f"z {Z[0]:g}-{Z[1]:g} mm; {machines} machines per cell; {n_held} held-out poses; leg noise 1 um")
    print("errors: position |p_reached - p_target|, orientation: angle of R_reached R_targetᵀ; "
          "both models aligned to the true frames first")

    # The alignment: closed form, checked once against scipy least_squares on the 12 variables.
    sim = mechcal.simulate(mech, poses(150, 0.1, 1), encoder_noise=LEG_SIGMA, machine_seed=1, seed=2)
    r = quiet(mechcal.calibrate, mech, self_data(sim, mech), sigma=SIGMA)
    _, before, after = align(r.d, sim.d_true)
    print(f"alignment check (150 poses, ±0.1): joints' RMS distance to the truth {1e3 * before:.1f} um "
          f"before, "
          f"{1e3 * after:.1f} um after; least_squares on 12 variables from there improves the cost by "
          f"{align_check(r.d, sim.d_true):.1e} (relative)")

    t0 = time.perf_counter()
    cells = {}
    total = len(counts) * len(tilts) * machines
    done = 0
    for tilt in tilts:
        for n in counts:
            cells[(tilt, XY, n)] = []
            for k in range(machines):
                cells[(tilt, XY, n)].append(one_case(mech, n, tilt, k, n_held, prior=prior))
                done += 1
                sys.stderr.write(f"\r  sweep {done}/{total} ({time.perf_counter() - t0:.0f} s)  ")
    variations = [(0.1, 300), (0.3, 300)] if not args.quick else [(0.1, 300)]
    variations = [(t, n) for t, n in variations if n in counts or args.quick]
    trans = {}
    for tilt, n in variations:
        for name in ("small", "large"):
            xy, z = TRANSLATIONS[name]
            trans[(tilt, xy, n)] = [one_case(mech, n, tilt, k, n_held, xy, z, prior=prior)
                                    for k in range(machines)]
            el = time.perf_counter() - t0
            sys.stderr.write(f"\r  translation variation tilt {tilt} {name} ({el:.0f} s)  ")
    sys.stderr.write("\n")
    sys.stdout.flush()

    keys = [(tilt, XY, n) for tilt in tilts for n in counts]
    tkeys = []
    for tilt, n in variations:
        for name in ("small", "base", "large"):
            xy = TRANSLATIONS[name][0]
            if name != "base" or (tilt, xy, n) in cells:
                tkeys.append((tilt, xy, n))
    table = {**cells, **trans}
    print(f"\nA. Measured held-out errors (medians over {machines} machines; 'worse': machines where the "
          f"calibrated model's RMS position error exceeds the nominal's)")
    print("   joint-aligned: both models moved into the true frames by the best rigid fit of their joints;")
    print(f"   best frames: the 12 frame variables fitted to the positioning errors at {N_FRAME} other poses")
    print(HEAD_A)
    print(UNITS_A)
    for key in keys:
        print(row_a(*key, table[key]))
    print("   translation range (x, y ±xy mm; z 700-737.5 for ±25, 650-800 for ±100, 600-850 for ±200):")
    for key in tkeys:
        print(row_a(*key, table[key]))
    print("\nB. Predicted RMS position errors (calibrated: result.covariance; nominal: the design's "
          "manufacturing-error prior),\n   measured/predicted (median), and the conditioning")
    print(HEAD_B)
    print(UNITS_B)
    for key in keys:
        print(row_b(*key, table[key]))
    print("   translation range:")
    for key in tkeys:
        print(row_b(*key, table[key]))

    # ------------------------------------------------------------------ exponents
    print("\nExponents vs tilt range (log-log least squares over the tilts, medians over machines)")
    print(f"  {'poses':>5}  {'1/sigma_min':>11}  {'worst inv se':>12}  {'cal pos rms':>11}  {'pred cal':>8}  "
          f"{'best frames: cal':>16}  {'pred cal':>8}")
    lt = np.log(tilts)
    for n in counts:
        cols = []
        for key in ("bound", "worst_se", "cal", "pred_cal", "cal_best", "pred_cal_best"):
            i = None if key in ("bound", "worst_se") else 0
            y = np.array([med(cells[(t, XY, n)], key, i) for t in tilts])
            good = np.isfinite(y) & (y > 0)
            cols.append(np.polyfit(lt[good], np.log(y[good]), 1)[0] if good.sum() >= 2 else np.nan)
        print(f"  {n:5d}  {cols[0]:11.2f}  {cols[1]:12.2f}  {cols[2]:11.2f}  {cols[3]:8.2f}  "
              f"{cols[4]:16.2f}  {cols[5]:8.2f}")
    print("  (the bound falls as tilt^exponent; and vs poses: at fixed tilt it should fall as poses^-0.5)")
    for tilt in tilts:
        y = np.array([med(cells[(tilt, XY, n)], "bound") for n in counts])
        print(f"  tilt {tilt:4.2f}: 1/sigma_min vs poses exponent "
              f"{np.polyfit(np.log(counts), np.log(y), 1)[0]:.2f}")

    # ------------------------------------------------------------------ does the prediction warn?
    allc = [c for cs in list(cells.values()) + list(trans.values()) for c in cs if c["ok"]]
    print(f"\nPrediction over all {len(allc)} calibrations:")
    for label, cal, nom, pc, pn in (
            ("joint-aligned", "cal", "nom", "pred_cal", "pred_nom"),
            ("best frames", "cal_best", "nom_best", "pred_cal_best", "pred_nom_best")):
        worse = np.array([c[cal][0] > c[nom][0] for c in allc])
        pred_ratio = np.array([c[pc][0] / c[pn][0] for c in allc])
        ratio = np.array([c[cal][0] / c[pc][0] for c in allc])
        ratio_n = np.array([c[nom][0] / c[pn][0] for c in allc])
        q = np.percentile(ratio, [10, 90])
        qn = np.percentile(ratio_n, [10, 90])
        print(f"  {label}: measured / predicted RMS position error: calibrated median {np.median(ratio):.2f} "
              f"(10-90%: {q[0]:.2f}-{q[1]:.2f}); nominal (prior) median "
              f"{np.median(ratio_n):.2f} ({qn[0]:.2f}-{qn[1]:.2f}); calibrated measured worse than the "
              f"nominal in {worse.sum()}")
        half = np.array([c[cal][0] < 0.5 * c[nom][0] for c in allc])
        for margin in (1.0, 0.7, 0.5, 0.3):
            w = pred_ratio > margin
            print(f"    rule 'warn if predicted calibrated RMS > {margin:.1f} x predicted nominal': warned "
                  f"{w.sum()}; missed {np.sum(~w & worse)} of the {worse.sum()} worse; warned but better "
                  f"{np.sum(w & ~worse)}; warned though better than half the nominal {np.sum(w & half)}")
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: hexapod self-calibration against the Cramér-Rao bound and a Monte Carlo.

The 7-leg hexapod, ``--poses`` (1000) poses with tilts uniform in ±0.3 rad
(x, y in ±100 mm, z 650-800 mm), 1 um noise on the seven leg readings; every
pose is unmeasured (legs only).

(a) The Cramér-Rao bound, independently of mechcal's solver: all unknowns are
    stacked (49 parameters and 6 coordinates per pose), the full Jacobian of
    the 7 n leg constraints is taken at the truth (``mech.jacobians``) and
    whitened by the noise, and ``(JᵀJ)⁺`` is computed twice: densely (eigh of
    the whole 6049 x 6049 normal matrix, the 12 smallest eigenvalues dropped)
    and by the block structure (the Schur complement of the pose blocks, own
    numpy code).  The bound of each invariant (base joint distances |bi-bj|,
    platform joint distances |ai-aj|, leg offsets l0_i) follows by the delta
    method, with gradients from central differences of ``mech.invariants``.
(b) One calibration: every invariant within 4 CRB standard deviations of the
    truth; the reported ``result.invariants.std_error`` against the CRB.
(c) Monte Carlo: ``--draws`` (200) noise draws of the same machine and poses,
    each calibrated; the spread of every invariant over the draws against the
    reported standard errors (median over draws).  Targets: median ratio
    reported/MC in 0.9-1.1, every invariant in 0.75-1.3.

Timing: the wall time per calibration, and its ratio to one evaluation of
``mech.jacobians`` on the same poses (timed interleaved, the same run's baseline).

Run from the repository root::

    python benchmarks/selfcal_crb.py [--quick] [--poses 1000] [--draws 200] [--no-dense]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import scipy.linalg as sl
from selfcal_common import LEG_SIGMA, SIGMA, header, hexapod7, mechcal, poses, quiet, self_data


def invariant_gradients(mech, d, rel_step=1e-6):
    """``(names, values, grad (k, p))`` of ``mech.invariants`` by central differences."""
    base = mech.invariants(d)
    names = tuple(base)
    grad = np.empty((len(names), d.size))
    for j in range(d.size):
        h = rel_step * max(1.0, abs(d[j]))
        up, down = d.copy(), d.copy()
        up[j] += h
        down[j] -= h
        fu, fd = mech.invariants(up), mech.invariants(down)
        grad[:, j] = [(fu[n][0] - fd[n][0]) / (2 * h) for n in names]
    return names, np.array([base[n][0] for n in names]), grad


def pinv_psd(M, n_null):
    """Pseudo-inverse of a symmetric PSD matrix with its ``n_null`` smallest eigenvalues dropped.

    Returns ``(pinv, eigenvalues ascending, eigenvectors)``.
    """
    w, U = sl.eigh(M, driver="evd")
    keep = np.arange(w.size) >= n_null
    return (U[:, keep] / w[keep]) @ U[:, keep].T, w, U


def crb_schur(Jd, Jv):
    """The parameters' block of ``(JᵀJ)⁺`` by the Schur complement of the pose blocks.

    ``Jd (n, m, p)``, ``Jv (n, m, q)``: whitened.  Returns ``(C (p, p), eigenvalues of the Schur
    complement (ascending), its eigenvectors)``.
    """
    A = np.einsum("nmi,nmj->ij", Jd, Jd)
    B = np.einsum("nmi,nmk->nik", Jd, Jv)              # (n, p, q)
    D = np.einsum("nmk,nml->nkl", Jv, Jv)              # (n, q, q), each invertible
    S = A - np.einsum("nik,nkl,njl->ij", B, np.linalg.inv(D), B)
    S = 0.5 * (S + S.T)
    return pinv_psd(S, 12)


def crb_dense(Jd, Jv):
    """The parameters' block of the dense ``(JᵀJ)⁺`` over all ``p + q n`` unknowns."""
    n, m, p = Jd.shape
    q = Jv.shape[2]
    J = np.zeros((n * m, p + n * q))
    J[:, :p] = Jd.reshape(n * m, p)
    for j in range(n):
        J[j * m:(j + 1) * m, p + j * q:p + (j + 1) * q] = Jv[j]
    F = J.T @ J
    del J
    Fp, w, _ = pinv_psd(F, 12)
    return Fp[:p, :p].copy(), w


def summary(x):
    x = np.asarray(x, float)
    return f"min {np.min(x):.3f}  median {np.median(x):.3f}  max {np.max(x):.3f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="200 poses, 30 draws (< 1 min)")
    ap.add_argument("--poses", type=int, default=None)
    ap.add_argument("--draws", type=int, default=None)
    ap.add_argument("--tilt", type=float, default=0.3)
    ap.add_argument("--machine-seed", type=int, default=1)
    ap.add_argument("--pose-seed", type=int, default=0)
    ap.add_argument("--no-dense", action="store_true", help="skip the dense (JᵀJ)⁺ (Schur complement only)")
    args = ap.parse_args(argv)
    n = args.poses or (200 if args.quick else 1000)
    draws = args.draws or (30 if args.quick else 200)

    header("selfcal_crb: hexapod (7 legs) self-calibration vs the Cramér-Rao bound and a Monte Carlo")
    mech = hexapod7()
    targets = poses(n, tilt=args.tilt, seed=args.pose_seed)
    sim0 = mechcal.simulate(mech, targets, encoder_noise=LEG_SIGMA, machine_seed=args.machine_seed, seed=0)
    d_true = sim0.d_true
    print(f"{n} poses, tilts ±{args.tilt} rad, x, y ±100 mm, z 650-800 mm; leg noise {LEG_SIGMA * 1e3:g} um; "
          f"machine_seed {args.machine_seed}, pose seed {args.pose_seed}; unknowns 49 + 6 x {n} = "
          f"{49 + 6 * n}, equations {7 * n}")

    # ------------------------------------------------------------------ (a) CRB
    t0 = time.perf_counter()
    _, Jd, _, Jv = mech.derivatives(d_true, sim0.S_true, targets)
    Jd, Jv = Jd / LEG_SIGMA, Jv / LEG_SIGMA
    names, truth, grad = invariant_gradients(mech, d_true)
    C_schur, w_schur, U_schur = crb_schur(Jd, Jv)
    t_schur = time.perf_counter() - t0
    crb = np.sqrt(np.einsum("ip,pq,iq->i", grad, C_schur, grad))
    print("\n(a) Cramér-Rao bound at the truth (whitened: sigma known, not estimated)")
    rank = int((w_schur > 1e-9 * w_schur[-1]).sum())
    print(f"  Schur complement (49 x 49): eigenvalues 12th / 13th smallest: {w_schur[11]:.3g} / "
          f"{w_schur[12]:.3g} (gap {w_schur[12] / max(abs(w_schur[11]), 1e-300):.2g}); rank {rank}; "
          f"{t_schur:.2f} s")
    # Each invariant's gradient must lie in the row space (gauge-invariant): its part along the null space.
    N = U_schur[:, :12]
    along = np.linalg.norm(grad @ N, axis=1) / np.linalg.norm(grad, axis=1)
    print(f"  invariants' gradients along the 12 null directions: max {along.max():.1e} "
          f"(relative; 0 = estimable)")
    if not args.no_dense:
        t0 = time.perf_counter()
        C_dense, w_dense = crb_dense(Jd, Jv)
        t_dense = time.perf_counter() - t0
        crb_d = np.sqrt(np.einsum("ip,pq,iq->i", grad, C_dense, grad))
        print(f"  dense (JᵀJ)⁺ over {49 + 6 * n} unknowns: 12 smallest eigenvalues <= {w_dense[11]:.2g}, "
              f"13th {w_dense[12]:.3g}; {t_dense:.1f} s; CRB dense vs Schur: max relative difference "
              f"{np.max(np.abs(crb_d / crb - 1)):.1e}")
    print(f"  CRB of the invariants (um): {summary(1e3 * crb)}")

    # ------------------------------------------------------------------ (b) one calibration
    t0 = time.perf_counter()
    r0 = quiet(mechcal.calibrate, mech, self_data(sim0, mech), sigma=SIGMA)
    t_one = time.perf_counter() - t0
    inv0 = r0.invariants
    assert tuple(inv0.names) == names, "invariant names differ from mech.invariants"
    z0 = (inv0.values - truth) / crb
    rep_crb = inv0.std_error / crb
    print(f"\n(b) one calibration (noise seed 0): rank {r0.rank}, {len(r0.null_space)} null directions, "
          f"verdict {r0.verdict.code}, sigma_hat {r0.sigma_hat:.4f}, {r0.n_iterations} iterations, "
          f"{t_one:.2f} s")
    worst = names[int(np.argmax(np.abs(z0)))]
    print(f"  max |value - truth| / CRB = {np.abs(z0).max():.2f} (target < 4) at {worst}")
    print(f"  reported std_error / CRB: {summary(rep_crb)}")

    # ------------------------------------------------------------------ (c) Monte Carlo
    vals = np.empty((draws, len(names)))
    ses = np.empty((draws, len(names)))
    t_cal, t_jac = [], []
    codes, ranks, reasons = {}, {}, {}
    start = time.perf_counter()
    for k in range(draws):
        sim = mechcal.simulate(mech, targets, encoder_noise=LEG_SIGMA, machine_seed=args.machine_seed,
                               seed=1000 + k)
        data = self_data(sim, mech)
        t0 = time.perf_counter()
        r = quiet(mechcal.calibrate, mech, data, sigma=SIGMA)
        t_cal.append(time.perf_counter() - t0)
        t0 = time.perf_counter()                   # the same run's baseline: one derivatives sweep
        mech.derivatives(r.d, data.S, r.outputs.value)
        t_jac.append(time.perf_counter() - t0)
        vals[k] = r.invariants.values
        ses[k] = r.invariants.std_error
        codes[r.verdict.code] = codes.get(r.verdict.code, 0) + 1
        if r.verdict.code != "explains":
            reasons.setdefault(r.verdict.code, []).append((1000 + k, r.verdict.reasons))
        ranks[r.rank] = ranks.get(r.rank, 0) + 1
        el = time.perf_counter() - start
        left = el / (k + 1) * (draws - k - 1)
        sys.stderr.write(f"\r  Monte Carlo {k + 1}/{draws}: {el:.0f} s elapsed, ~{left:.0f} s left  ")
        sys.stderr.flush()
    sys.stderr.write("\n")
    mc_std = vals.std(axis=0, ddof=1)
    mc_mean = vals.mean(axis=0)
    rep = np.median(ses, axis=0)
    ratio = rep / mc_std
    bias_z = (mc_mean - truth) / (mc_std / np.sqrt(draws))
    print(f"\n(c) Monte Carlo: {draws} noise draws (seeds 1000...), same machine and poses; "
          f"verdicts {codes}, ranks {ranks}")
    for code, items in reasons.items():
        for seed, why in items:
            print(f"  {code} at noise seed {seed}: " + "; ".join(str(x) for x in why)[:400])
    q1, q3 = np.percentile(t_cal, [25, 75])
    print(f"  wall time per calibration: median {np.median(t_cal):.3f} s (quartiles {q1:.3f}-{q3:.3f}); "
          f"per calibration / one derivatives sweep of the {n} poses: median "
          f"{np.median(np.array(t_cal) / np.array(t_jac)):.0f}x (paired)")

    # ------------------------------------------------------------------ table
    print("\n  invariant      truth (mm)    CRB um  rep(b)/CRB   z(b)   MC std um  rep/MC  MC/CRB  bias z")
    for i, nm in enumerate(names):
        print(f"  {nm:<12} {truth[i]:12.5f} {1e3 * crb[i]:9.3f} {rep_crb[i]:10.3f} {z0[i]:7.2f} "
              f"{1e3 * mc_std[i]:10.3f} {ratio[i]:7.3f} {mc_std[i] / crb[i]:7.3f} {bias_z[i]:7.2f}")
    print(f"\n  reported std_error / MC std (median over draws of the reported): {summary(ratio)}")
    print(f"  MC std / CRB: {summary(mc_std / crb)};  reported / CRB: {summary(rep / crb)}")
    print(f"  bias (MC mean - truth) / (MC std / sqrt(draws)): max |.| {np.abs(bias_z).max():.2f}")
    rel = 1 / np.sqrt(2 * (draws - 1))
    print(f"  (the MC std of {draws} draws itself scatters by ~{100 * rel:.0f}% per invariant)")
    outside = [(names[i], ratio[i]) for i in np.flatnonzero((ratio < 0.75) | (ratio > 1.3))]
    print("  outside 0.75-1.3: " + (", ".join(f"{a} ({b:.3f})" for a, b in outside) if outside else "none"))

    ok_b = np.abs(z0).max() < 4
    ok_med = 0.9 <= np.median(ratio) <= 1.1
    ok_all = not outside
    print(f"\nTARGETS: (b) every invariant within 4 CRB sd: {'PASS' if ok_b else 'FAIL'} "
          f"(max {np.abs(z0).max():.2f}); "
          f"(c) median reported/MC in 0.9-1.1: {'PASS' if ok_med else 'FAIL'} ({np.median(ratio):.3f}); "
          f"none outside 0.75-1.3: {'PASS' if ok_all else 'FAIL'}")
    return 0 if (ok_b and ok_med and ok_all) else 1


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: the redundancy experiment on the Trijoint 900H with an encoder on O54.

External against self against mixed calibration, over pose counts and sensor
subsets.  The Trijoint with ``encoder: O54`` (11 parameters: the 10 of the
machine and the encoder's zero offset ``e54``), simulated machines
``--machines`` (machine seeds 1...), random targets over the pin plate's
rectangle, 2 um noise on ``xV, yV`` (the external instrument), ``--angle-noise``
(5 urad) on the encoder.  Sensor subsets:

* ``external``: ``xV, yV`` measured, no encoder (the plain Trijoint, 10 parameters);
* ``external + encoder``: ``xV, yV, phi54`` measured;
* ``self``: ``phi54`` only, ``xV, yV`` unmeasured (one equation per pose);
* ``self, xV measured``: ``xV, phi54`` measured, ``yV`` unmeasured;
* ``self + 6 external``: the self poses and 6 more fully measured ones.

Printed per cell (medians over the machines): the rank of the fit (of the
free parameters), the calibrability ``C`` with unit-norm columns (inf where
rank-deficient), the standard errors of ``l3`` and ``l4`` (um; both are
identified in every subset) and the held-out RMS positioning error (um) of
the true machine commanded by the calibrated model on a 30 x 30 grid over the
plate, where the fit fixes the frames (full rank; self-calibration alone
does not see where the machine is, nor the spindle offset ``x4V, y4V``).

    python benchmarks/selfcal_redundancy.py [--machines 5] [--counts 30,99,300] [--angle-noise 5e-6]
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from dataclasses import replace

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from _common import git_state  # noqa: E402

import mechcal  # noqa: E402
from mechcal.simulation import grid, random_targets  # noqa: E402

NOISE = 0.002             # mm, the external instrument per axis


def held_out_rms(mech, d_hat, d_true, targets):
    """RMS length (um) of the true position minus the target when ``d_hat`` commands the inputs."""
    S = mech.inverse(d_hat, targets)
    err = mech.forward(d_true, S)[:, :2] - targets[:, :2]
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) * 1000.0


def fit(mech, data, sigma):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return mechcal.calibrate(mech, data, sigma=sigma)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--machines", type=int, default=5)
    ap.add_argument("--counts", default="30,99,300")
    ap.add_argument("--angle-noise", type=float, default=5e-6, help="encoder noise, rad (default 5e-6)")
    args = ap.parse_args(argv)
    counts = [int(c) for c in args.counts.split(",")]
    print(f"selfcal_redundancy: Trijoint 900H with an encoder on O54; mechcal {git_state(ROOT)}")
    plain = mechcal.load_mechanism("trijoint_900h")
    enc = mechcal.load_mechanism("trijoint_900h", encoder="O54")
    plate = plain.design.extras["pin_plate"]
    task = grid(enc, (30, 30), plate["x"], plate["y"])
    sig_ext = {"xV": NOISE, "yV": NOISE}
    sig_enc = {**sig_ext, "phi54": args.angle_noise}
    print(f"{args.machines} machines; random targets over the plate x {plate['x']}, y {plate['y']} mm; "
          f"noise {NOISE * 1000:g} um on xV, yV, {args.angle_noise * 1e6:g} urad on phi54; held-out: "
          f"30 x 30 grid")
    subsets = ("external", "external + encoder", "self", "self, xV measured", "self + 6 external")
    cells = {}
    for n in counts:
        for k in range(args.machines):
            rng = np.random.default_rng([n, k])
            targets = random_targets(enc, n, plate["x"], plate["y"], rng)
            extra = random_targets(enc, 6, plate["x"], plate["y"], rng)
            seeds = dict(machine_seed=1 + k, seed=100 + k)
            runs = {}
            s = mechcal.simulate(plain, targets[:, :2], noise=NOISE, **seeds)
            runs["external"] = (plain, fit(plain, s.data, sig_ext), s.d_true)
            noise = {"xV": NOISE, "yV": NOISE, "phi54": args.angle_noise}
            full = mechcal.simulate(enc, targets, noise=noise, **seeds)
            runs["external + encoder"] = (enc, fit(enc, full.data, sig_enc), full.d_true)
            self_ = mechcal.simulate(enc, targets, noise=noise, unmeasured=["xV", "yV"], **seeds)
            runs["self"] = (enc, fit(enc, self_.data, {"phi54": args.angle_noise}), self_.d_true)
            part = mechcal.simulate(enc, targets, noise=noise, unmeasured=["yV"], **seeds)
            runs["self, xV measured"] = (enc, fit(enc, part.data, sig_enc), part.d_true)
            ext = mechcal.simulate(enc, extra, noise=noise, seed=900 + k, machine_seed=1 + k).data
            ext = replace(ext, pose=ext.pose + 10**6)
            runs["self + 6 external"] = (enc, fit(enc, [self_.data, ext], sig_enc), self_.d_true)
            for name, (mech, r, d_true) in runs.items():
                names = list(r.parameter_names)
                se = [r.std_error[names.index(p)] * 1000 for p in ("l3", "l4")]
                full_rank = r.rank == int(np.sum(r.free))
                rms = held_out_rms(mech, r.d, d_true, task if mech is enc else task[:, :2]) if full_rank \
                    else np.nan
                cells.setdefault((name, n), []).append(
                    (r.rank, int(np.sum(r.free)), r.calibrability["scaled"], se[0], se[1], rms))
    print(f"\n{'sensors':22}{'poses':>6}{'rank':>8}{'C (unit-norm)':>15}{'SE l3 um':>10}{'SE l4 um':>10}"
          f"{'held-out RMS um':>17}")
    for name in subsets:
        for n in counts:
            v = np.array([c for c in cells[(name, n)]], dtype=float)
            med = np.r_[np.median(v[:, :5], axis=0), np.nanmedian(v[:, 5]) if np.isfinite(v[:, 5]).any()
                        else np.nan]
            rank = f"{int(med[0])}/{int(med[1])}"
            c = f"{med[2]:.3g}" if np.isfinite(med[2]) else "inf"
            rms = f"{med[5]:.2f}" if np.isfinite(med[5]) else "- (frames unseen)"
            print(f"{name:22}{n:>6}{rank:>8}{c:>15}{med[3]:>10.2f}{med[4]:>10.2f}{rms:>17}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Checks of the hand-written models against mechcal, and their timing (not a benchmark).

:func:`check_model` is what the benchmarks call (``scipy_harness`` re-exports
it); ``python benchmarks/model_checks.py`` checks every model on typical
inputs (Trijoint pin plate, UR10-like arm in position and pose, 7-leg hexapod
at 10^3 and 10^4 poses) and prints a ``MODELS:`` line.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
for _p in (HERE, os.path.dirname(HERE)):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from independent_models import HexapodModel, SerialModel, TrijointModel  # noqa: E402

__all__ = ["independent_model", "interleaved", "check_model", "ModelCheck"]


def independent_model(mech):
    """The hand-written model of ``mech`` (Trijoint without encoder, serial_mdh, hexapod)."""
    if mech.name == "trijoint_900h" and getattr(mech, "encoder", "none") == "none":
        return TrijointModel(getattr(mech, "assembly_mode", 1))
    if mech.name == "serial_mdh":
        return SerialModel.of(mech)
    if mech.name == "hexapod":
        return HexapodModel(mech.legs)
    raise ValueError(f"no independent model of {mech.name}")


def interleaved(fns, rounds=9, target=0.02):
    """Per-call times ``{name: array (rounds,)}`` of zero-argument callables, interleaved.

    Each round calls every function ``number`` times (chosen so that a round of
    the slowest takes about ``target`` s), in an order rotated per round.
    """
    names = list(fns)
    for fn in fns.values():
        fn()
    t0 = time.perf_counter()
    for fn in fns.values():
        fn()
    number = max(1, int(target / max((time.perf_counter() - t0) / len(fns), 1e-7)))
    out = {k: [] for k in names}
    for rnd in range(rounds):
        for k in names[rnd % len(names):] + names[:rnd % len(names)]:
            fn = fns[k]
            t = time.perf_counter()
            for _ in range(number):
                fn()
            out[k].append((time.perf_counter() - t) / number)
    return {k: np.array(v) for k, v in out.items()}


@dataclass
class ModelCheck:
    """What :func:`check_model` found (relative errors; times in s per call)."""

    label: str
    n: int
    err_f: float
    err_jd: float
    err_jv: float
    err_fd: float
    ok: bool
    t_model: float
    t_mechcal: float
    t_generated: float
    ratio: float
    ratio_min: float

    @property
    def no_slower(self) -> bool:
        return self.ratio <= 1.0


def _rel(a, b) -> float:
    """``max |a - b| / max |b|``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a - b), initial=0.0))


def _rel_columns(a, b) -> float:
    """The largest per-column relative error of Jacobians ``(n, m, p)``.

    Each column against its own largest value, but at least ``1e-3`` of the whole
    Jacobian's: a column that vanishes at this design (a tool point on a joint axis)
    holds rounding only (1e-13 of the positions), which no relative error can compare.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    diff = np.abs(a - b).max(axis=(0, 1))
    ref = np.abs(b).max(axis=(0, 1))
    floor = 1e-3 * float(ref.max(initial=0.0)) or 1.0
    return float(np.max(diff / np.maximum(ref, floor), initial=0.0))


def _central_differences(model, d, S, V):
    """``df/dd`` of ``model`` by central differences (step ``1e-6 max(1, |d_j|)``)."""
    d = np.asarray(d, float)
    cols = []
    for j in range(d.size):
        h = 1e-6 * max(1.0, abs(d[j]))
        e = np.zeros_like(d)
        e[j] = h
        cols.append((model.f_and_df_dd(d + e, S, V)[0] - model.f_and_df_dd(d - e, S, V)[0]) / (2 * h))
    return np.stack(cols, axis=-1)


def check_model(model, mech, d, S, V, *, label=None, rtol=1e-10, rounds=9, out=print) -> ModelCheck:
    """An independent model against mechcal's ``f_and_df_dd`` at ``(d, S, V)``, and both timed.

    Values: ``max |f - f_mechcal| / max |f_mechcal|`` and the largest per-column
    relative error of ``df/dd`` (and of ``df/dV`` where both give it), each
    ``<= rtol``; the model's ``df/dd`` against its own central differences
    (truncation error about 1e-9: tolerance 1e-6).  Time: ``model.f_and_df_dd``,
    ``mech.f_and_df_dd`` and mechcal's generated code alone (``mech._code.f_dd``),
    interleaved; the ratio is the median of the per-round ratios model / mechcal.
    Prints one line (``out``) and returns a :class:`ModelCheck`.
    """
    label = label or mech.name
    S, V = np.asarray(S, float), np.asarray(V, float)
    f_ref, J_ref = mech.f_and_df_dd(d, S, V)
    f, J = model.f_and_df_dd(d, S, V)
    err_f, err_jd = _rel(f, f_ref), _rel_columns(J, J_ref)
    err_jv = float("nan")
    if not getattr(model, "explicit", True):
        err_jv = _rel_columns(model.jacobians(d, S, V)[2], mech.derivatives(d, S, V).df_dv)
    err_fd = _rel_columns(J, _central_differences(model, d, S, V))
    ok = max(err_f, err_jd, 0.0 if np.isnan(err_jv) else err_jv) <= rtol and err_fd <= 1e-6
    fns = {"model": lambda: model.f_and_df_dd(d, S, V), "mechcal": lambda: mech.f_and_df_dd(d, S, V)}
    code = getattr(mech, "_code", None)
    if code is not None and hasattr(code, "f_dd"):
        dd = np.asarray(d, float)
        fns["generated"] = lambda: code.f_dd(dd, S, V)
    t = interleaved(fns, rounds=rounds)
    ratio = float(np.median(t["model"] / t["mechcal"]))
    ratio_min = float(t["model"].min() / t["mechcal"].min())
    med = {k: float(np.median(v)) for k, v in t.items()}
    res = ModelCheck(label, len(S), err_f, err_jd, err_jv, err_fd, ok, med["model"], med["mechcal"],
                     med.get("generated", float("nan")), ratio, ratio_min)
    jv = "" if np.isnan(err_jv) else f", df/dV {err_jv:.1e}"
    gen = "" if "generated" not in med else f" (generated code alone {med['generated'] * 1e6:.1f} us)"
    out(f"model check {label} ({len(S)} poses): f {err_f:.1e}, df/dd {err_jd:.1e}{jv} relative to mechcal "
        f"(tolerance {rtol:g}): {'OK' if ok else 'MISMATCH'}; df/dd vs central differences {err_fd:.1e}")
    out(f"  time per call (median of {rounds} interleaved rounds): independent {med['model'] * 1e6:.1f} us, "
        f"mechcal f_and_df_dd {med['mechcal'] * 1e6:.1f} us{gen}; independent/mechcal {ratio:.2f} "
        f"(of minima {ratio_min:.2f}): {'no slower' if res.no_slower else 'SLOWER'}")
    return res


# ---------------------------------------------------------------------------- self-check
def main(argv=None):
    """Check every independent model against mechcal on typical inputs, and time both."""
    import argparse

    import mechcal
    from mechcal.simulation import pin_plate

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--rounds", type=int, default=9, help="interleaved timing rounds (default 9)")
    args = ap.parse_args(argv)
    from _common import git_state

    print(f"model_checks: the hand-written models against mechcal; mechcal at "
          f"{git_state(os.path.dirname(HERE))}")
    checks = []
    m = mechcal.load_mechanism("trijoint_900h")
    sim = mechcal.simulate(m, pin_plate(m), noise=0.002, machine_seed=1, seed=2)
    checks.append(check_model(independent_model(m), m, m.nominal, sim.data.S, sim.data.V,
                              label="trijoint_900h pin plate, at the nominal", rounds=args.rounds))
    rng = np.random.default_rng(0)
    ur = mechcal.load_mechanism("serial_mdh")
    for measure in ("position", "pose"):
        arm = mechcal.load_mechanism("serial_mdh", design={**_design_of(ur), "measure": measure})
        S = rng.uniform(-2.5, 2.5, (50, 6))
        d_true = arm.nominal + rng.uniform(-1, 1, arm.nominal.size) * np.where(
            np.array(arm.parameter_kinds) == "length", 1.0, 2e-3)
        V = arm.forward(d_true, S)
        checks.append(check_model(independent_model(arm), arm, arm.nominal, S, V, rounds=args.rounds,
                                  label=f"serial_mdh UR10-like, {measure}, at the nominal"))
    hexa = mechcal.load_mechanism("hexapod", legs=7)
    for n in (1000, 10_000):
        V = hexa.random_poses(n, rng)
        S = hexa.inverse(hexa.nominal + rng.uniform(-0.2, 0.2, hexa.nominal.size), V)
        checks.append(check_model(independent_model(hexa), hexa, hexa.nominal, S, V,
                                  label="hexapod 7 legs, at the nominal", rounds=args.rounds))
    bad = [c.label for c in checks if not c.ok]
    slow = [c.label for c in checks if not c.no_slower]
    print(f"MODELS: {len(checks) - len(bad)}/{len(checks)} agree with mechcal to 1e-10; "
          f"{len(checks) - len(slow)}/{len(checks)} no slower than mechcal's f_and_df_dd"
          + (f" (slower: {'; '.join(slow)})" if slow else ""))
    return 1 if bad else 0


def _design_of(mech) -> dict:
    """A design mapping of ``mech`` (units, joints, measure, nominal) to vary options of."""
    design = mech.design
    return {"units": dict(design.units), "joints": list(mech.joints), "measure": mech.measure,
            "nominal": dict(design.nominal)}


if __name__ == "__main__":
    sys.exit(main())

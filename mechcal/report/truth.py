"""Identified against true values, for simulated data whose truth file lies beside the data file.

``mechcal simulate -o NAME.csv`` writes ``NAME.truth.yaml`` with the machine
it simulated (``d_true``, in the mechanism's units; see
:mod:`mechcal.cli.simulate`).  The report reads it here, never the engine:
a calibration does not know whether its data were simulated.  A mixed
calibration (several data files) is compared where every file has a truth
file and they describe the same machine.

What is compared is what the data determine: the parameters with a standard
error and, where the mechanism names them, the gauge-invariant quantities
(a self-calibration does not determine the parameters that move with the
gauge: they are named, not compared).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..io import yamlfile
from ..stages.table import Column, Table, number, quantity, resolution_of

#: Truth files of the files of a mixed calibration describe one machine when their values agree to this.
SAME_MACHINE = 1e-12
#: |z| above this is emphasised (HTML).
STRONG_Z = 3.0


@dataclass(frozen=True)
class Truth:
    """The simulated machine of the calibration data.

    Attributes
    ----------
    paths : tuple of Path
        The truth files (one per data file).
    d_true : ndarray (p,)
        True values in the result's parameter order (NaN where the file has none).
    notes : tuple of str
        How the data were simulated (seeds, noise, errors the model lacks).
    equivalent : str
        Where ``d_true`` is the equivalent machine of :func:`equivalent_truth`: what was done.
    """

    paths: tuple
    d_true: np.ndarray
    notes: tuple = ()
    equivalent: str = ""

    @property
    def path(self) -> Path:
        return self.paths[0]

    @property
    def names(self) -> str:
        return " + ".join(p.name for p in self.paths)

    def rows(self, result):
        """``(name, unit, true, identified - true, std error, z)`` per parameter; ``z`` is the
        difference in standard errors (NaN for fixed parameters and missing errors)."""
        out = []
        for j, name in enumerate(result.parameter_names):
            diff = float(result.d[j] - self.d_true[j])
            se = float(result.std_error[j])
            z = diff / se if np.isfinite(se) and se > 0 else np.nan
            out.append((name, result.parameter_units[j], float(self.d_true[j]), diff, se, z))
        return out

    def invariant_rows(self, result, mechanism):
        """The same rows for the gauge-invariant quantities not named like a parameter (empty where
        the result has none, or the mechanism or a true value is missing)."""
        inv = result.invariants
        if inv is None or not np.isfinite(self.d_true).all():
            return []
        try:
            true = mechanism.invariants(np.asarray(self.d_true, float))
        except Exception:  # noqa: BLE001 - a truth the mechanism cannot evaluate is just not compared
            return []
        if not true:
            return []
        out = []
        for name, value, se, unit in zip(inv.names, inv.values, inv.std_error, inv.units):
            if name in result.parameter_names or name not in true:
                continue
            t = float(true[name][0])
            diff = float(value - t)
            z = diff / se if np.isfinite(se) and se > 0 else np.nan
            out.append((name, unit, t, diff, float(se), z))
        return out


def truth_paths(result) -> tuple:
    """``<data file>.truth.yaml`` beside each calibration data file (empty unless every file has one)."""
    source = str(result.provenance.get("data_source", ""))
    if not source or source.startswith("<"):
        return ()
    paths = [Path(s.strip()).with_suffix(".truth.yaml") for s in source.split(" + ")]
    try:
        return tuple(paths) if all(p.is_file() for p in paths) else ()
    except OSError:             # a name the system cannot take (a data file's name near the limit)
        return ()


def truth_path(result) -> Path | None:
    """The truth file of single-file calibration data, or None."""
    paths = truth_paths(result)
    return paths[0] if len(paths) == 1 else None


def _load(path, result):
    try:
        data = yamlfile.load_file(path, "truth file").data
    except UserError:
        return None
    if not isinstance(data, dict) or data.get("mechanism") != result.mechanism \
            or not isinstance(data.get("d_true"), dict):
        return None
    recorded = data.get("data_sha256")
    if recorded is not None and " + " not in str(result.provenance.get("data_source", "")) \
            and recorded != result.provenance.get("data_sha256"):
        return None             # the truth of another data file (a pair torn by a kill)
    return data


def read_truth(result, mechanism=None, calibration=None) -> Truth | None:
    """The truth of ``result``'s calibration data, or None (no truth file, another mechanism, a
    file that is not a truth file, or the files of a mixed calibration disagree: then the report
    just has no comparison).

    With the mechanism and the calibration data, a truth with errors in parameters the fit held
    (not identifiable) is re-expressed as the equivalent machine (:func:`equivalent_truth`).
    """
    truth = _read(result)
    if truth is None or mechanism is None or calibration is None:
        return truth
    return equivalent_truth(result, truth, mechanism, calibration)


def equivalent_truth(result, truth: Truth, mechanism, calibration) -> Truth:
    """The truth with the held parameters at the values the fit held them at, the free ones fitted
    to the true machine's noise-free outputs at the calibration inputs.

    A free set without its redundant parameters (``free: identifiable``) absorbs the truth's errors
    in the held ones: a first joint's true position error appears in the base frame.  The estimate
    is then unbiased for this equivalent machine, not for the truth's own numbers, and ``z`` is
    meaningful only against it.  Unchanged where nothing held differs from the truth, for
    self-calibration (the invariants are compared) and where the fit fails.
    """
    import warnings
    from dataclasses import replace

    from ..core.calibrate import solve

    held = ~np.asarray(result.free, bool)
    d_true = truth.d_true
    if not held.any() or not np.isfinite(d_true).all() or np.array_equal(d_true[held], result.d[held]) \
            or calibration.self_calibration or not mechanism.explicit:
        return truth
    start = d_true.copy()
    start[held] = result.d[held]
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            V = np.asarray(mechanism.forward(d_true, calibration.S), float)
            fit = solve(mechanism, replace(calibration, V=V), free=list(np.asarray(result.parameter_names)
                                                                       [~held]), d0=start)
    except (UserError, ValueError, ArithmeticError, np.linalg.LinAlgError):
        return truth
    # Equivalent only where the free parameters reproduce the true machine (held ones the data could
    # have determined, fixed by the user, leave a misfit: then the truth is compared as it is).
    if not fit.status.converged or np.abs(fit.residual).max() > 1e-9 * max(1.0, float(np.abs(V).max())):
        return truth
    moved = int(np.sum(d_true[held] != result.d[held]))
    note = (f"true values of the free parameters re-expressed for the {moved} held one(s) the truth "
            f"moves (not identifiable: the free ones absorb them), fitted to the true machine's "
            f"noise-free outputs: the machine the data can tell apart")
    return replace(truth, d_true=fit.d, equivalent=note[0].upper() + note[1:])


def _read(result) -> Truth | None:
    paths = truth_paths(result)
    files = [_load(p, result) for p in paths]
    if not files or any(f is None for f in files):
        return None
    vectors = []
    for data in files:
        true = data["d_true"]
        vectors.append(np.array([float(true[n]) if isinstance(true.get(n), (int, float)) else np.nan
                                 for n in result.parameter_names]))
    d_true = vectors[0]
    for v in vectors[1:]:
        if not np.allclose(v, d_true, rtol=SAME_MACHINE, atol=0, equal_nan=True):
            return None
    notes = []
    seeds = [f"machine seed {d['machine_seed']}, noise seed {d.get('noise_seed')}" for d in files
             if "machine_seed" in d]
    if seeds:
        notes.append("; ".join(dict.fromkeys(seeds)))
    active = []
    for data in files:
        unmodelled = data.get("unmodelled")
        if isinstance(unmodelled, dict):
            active += [k for k in ("guide_bow", "guide_wave", "drive_error", "joint_play")
                       if isinstance(unmodelled.get(k), (int, float)) and unmodelled.get(k)]
    if any(isinstance(d.get("unmodelled"), dict) for d in files):
        notes.append("the simulated machine has errors the model lacks"
                     + (f" ({', '.join(dict.fromkeys(active))})" if active else "")
                     + ": the identified values absorb them, so they differ from the truth by more "
                       "than the noise explains")
    return Truth(tuple(paths), d_true, tuple(notes))


def truth_table(result, truth: Truth, mechanism=None) -> Table:
    """Identified against true: the parameters the data determine (all of them at full rank), then
    the gauge-invariant quantities, with ``z = (identified - true) / std error``."""
    rows = truth.rows(result)
    compared = [r for r in rows if np.isfinite(r[5])]
    full = len(compared) == len(rows)
    invariants = truth.invariant_rows(result, mechanism)
    cols = [Column("name", align="left"), Column("unit", align="left"), Column("true"),
            Column("identified - true"), Column("± s.e."), Column("z")]
    title = (f"Identified vs true (simulated data: {truth.names}"
             + (f"; {truth.notes[0]}" if truth.notes else "") + "):")
    t = Table(cols, title=title, css="truth")
    zs = []

    def add(name, unit, true, diff, se, z):
        zs.append(z) if np.isfinite(z) else None
        mark = "strong" if np.isfinite(z) and abs(z) > STRONG_Z else ""
        res = resolution_of(se)
        t.add(name, unit, f"{true:.10g}", quantity(diff, unit, res), quantity(se, unit, res) if res else "-",
              (number(z, "+.2f"), mark))

    if invariants:
        t.group("parameters the data determine")
    for r in (rows if full else compared):
        add(*r)
    if invariants:
        t.group("gauge-invariant quantities")
        for r in invariants:
            add(*r)
    notes = []
    if zs:
        z = np.asarray(zs)
        notes.append(f"z = (identified - true) / std error: RMS {np.sqrt(np.mean(z**2)):.2f}, largest |z| "
                     f"{np.abs(z).max():.2f} over {len(z)} quantities (about 1 and below ~3 where the "
                     f"model is right and the standard errors are honest)")
    skipped = [r[0] for r in rows if not np.isfinite(r[5])]
    if skipped and not full:
        notes.append(f"Not compared: {len(skipped)} parameter(s) without a standard error (they move "
                     f"with the gauge or are fixed; the invariants are what the data determine): "
                     f"{', '.join(skipped)}")
    if result.invariants is not None and not invariants and mechanism is None:
        notes.append("The gauge-invariant quantities are compared where the mechanism is given.")
    t.notes = tuple(notes) + tuple(n[0].upper() + n[1:] for n in truth.notes[1:]) \
        + ((truth.equivalent,) if truth.equivalent else ())
    return t

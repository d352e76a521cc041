"""The errors the report headlines: the measured outputs' errors before and after, and the worst poses.

What a user cares about is where the machine is against where the model puts
it: the errors of the *measured outputs* (measured minus the model's outputs
at the measured inputs), per output and as a distance (the length of each
pose's position error vector, planar or 3-D).  For an explicit mechanism they
are its residuals; for an implicit one (a hexapod, a 4-RPR: constraints on
leg lengths) they go through the model (:mod:`mechcal.report.evidence`
computes them), and the constraint residuals, what the fit minimises, are a
second table.  Outputs a pose does not measure (self-calibration) are never
shown as errors nor used to rank poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.uncertainty import null_space_text
from ..table import Column, Table, quantity

#: Poses listed as the worst after calibration.
WORST = 5


@dataclass(frozen=True)
class SetErrors:
    """The errors of one data set before and after the calibration (the data's units).

    Attributes
    ----------
    role : str
        ``calibration``, ``selection`` or ``validation``.
    pose : ndarray (n,)
    after : ndarray (n, m)
        Constraint residuals at the solution (the selected variant where the
        subspace stage chose one).
    before : ndarray (n, m) or None
        At the design (start) values; None where it was not computed.
    before_overall : (float, float) or None
        RMS and max over every channel at the design values, where ``before``
        is missing (the first iteration of the calibration).
    outputs, outputs_before : ndarray (n, q) or None
        The measured outputs' errors after and before (measured minus the
        model's outputs at the measured inputs); NaN where a pose does not
        measure an output; None where they are not known.
    """

    role: str
    pose: np.ndarray
    after: np.ndarray
    before: np.ndarray | None = None
    before_overall: tuple | None = None
    outputs: np.ndarray | None = None
    outputs_before: np.ndarray | None = None

    @property
    def measures_outputs(self) -> bool:
        return self.outputs is not None and bool(np.isfinite(self.outputs).any())


@dataclass(frozen=True)
class Outputs:
    """The mechanism's outputs as the error tables show them.

    Attributes
    ----------
    names, kinds : tuple of str
    position : tuple of int
        The length outputs whose vector is the position (two or more; else empty).
    through_model : bool
        True where the errors go through the model (implicit mechanisms: the
        outputs the model gives for the measured inputs); False where they are
        the residuals (explicit mechanisms).
    points : tuple of tuple of int
        Several measured points (markers): each one's three outputs, whose
        3-D distance the tables show per point (empty: one point or none).
    """

    names: tuple
    kinds: tuple
    position: tuple = ()
    through_model: bool = False
    points: tuple = ()


def channel_unit(result, j: int) -> str:
    """The data's unit of residual channel ``j``."""
    return result.length_unit if result.constraint_kinds[j] == "length" else result.angle_unit


def unit_of_kind(result, kind: str) -> str:
    return result.length_unit if kind == "length" else result.angle_unit


def unit_of(result) -> str:
    """The unit the residuals are reported in (length, or length / angle)."""
    lu = result.length_unit
    return lu if set(result.constraint_kinds) == {"length"} else f"{lu} / {result.angle_unit}"


def distance(residual: np.ndarray, columns) -> np.ndarray:
    """The length of each pose's error vector over ``columns`` ``(n,)`` (NaN where one is missing)."""
    return np.sqrt(np.sum(residual[:, list(columns)] ** 2, axis=1))


def distance_label(columns) -> str:
    return {2: "planar", 3: "3-D"}.get(len(columns), f"{len(columns)}-D")


def rms_max(x):
    x = np.asarray(x)
    x = x[np.isfinite(x)]
    return (float(np.sqrt(np.mean(x**2))), float(np.abs(x).max())) if x.size else (np.nan, np.nan)


def _set_label(e, of_outputs: bool = False) -> str:
    """``validation (357 poses)``; of the outputs' errors where not every pose measures one:
    ``calibration (12 of 312 poses)``."""
    n = len(e.pose)
    if of_outputs and e.outputs is not None:
        k = int(np.isfinite(e.outputs).any(axis=1).sum())
        if k < n:
            return f"{e.role} ({k} of {n} poses)"
    return f"{e.role} ({n} poses)"


def _rms_max_table(title, sets, rows, notes=(), first="", of_outputs=False) -> Table:
    """``rows``: ``(label, unit, [(before, after) per set])``, each an array of errors, an
    ``(rms, max)`` pair or None: their RMS and max before and after, set by set."""
    cols = [Column(first, align="left")]
    for e in sets:
        cols += [Column(stat, groups=(_set_label(e, of_outputs), state)) for state in ("before", "after")
                 for stat in ("RMS", "max")]
    t = Table(cols, title=title, notes=tuple(notes), css="errors")
    for label, unit, values in rows:
        cells = [label]
        for pair in values:
            for x in pair:
                rms, mx = (np.nan, np.nan) if x is None else x if isinstance(x, tuple) else rms_max(x)
                cells += [_q(rms, unit), _q(mx, unit)]
        t.add(*cells)
    return t


def _q(value, unit):
    if " / " in unit:           # channels of both kinds together: the data's units, as numbers
        return f"{value:.4g}" if np.isfinite(value) else "-"
    return quantity(value, unit)


def output_error_table(result, errors, outputs: Outputs | None) -> Table | None:
    """The measured outputs' errors of every data set that measures some, before and after."""
    sets = [e for e in errors if e.measures_outputs]
    if outputs is None or not sets:
        return None
    rows = []
    for k, (name, kind) in enumerate(zip(outputs.names, outputs.kinds)):
        values = [(None if e.outputs_before is None else e.outputs_before[:, k], e.outputs[:, k])
                  for e in sets]
        if any(np.isfinite(a).any() for _, a in values):
            rows.append((name, unit_of_kind(result, kind), values))
    pos = outputs.position
    for cols in outputs.points or ((pos,) if pos else ()):
        values = [(None if e.outputs_before is None else distance(e.outputs_before, cols),
                   distance(e.outputs, cols)) for e in sets]
        if any(np.isfinite(a).any() for _, a in values):
            label = (f"distance {', '.join(outputs.names[j] for j in cols)}" if outputs.points
                     else f"distance ({distance_label(cols)})")
            rows.append((label, result.length_unit, values))
    how = ("the model's outputs at the measured inputs" if outputs.through_model else "computed")
    what = f"measured - {how}"
    if outputs.points:
        what += (f"; distance: the length of each measured point's 3-D error vector ({len(outputs.points)} "
                 f"points) in each pose it is measured in")
    elif pos:
        names = ", ".join(outputs.names[j] for j in pos)
        what += f"; distance: the length of the {distance_label(pos)} error vector ({names}) of each pose"
    notes = []
    unmeasured = [e for e in errors if not e.measures_outputs]
    if unmeasured:
        notes.append(f"The {' and '.join(e.role for e in unmeasured)} data measure no output "
                     f"(self-calibration): their constraint residuals are below.")
    elif any(e.outputs is not None and not np.isfinite(e.outputs).all() for e in sets):
        notes.append("Outputs a pose does not measure (self-calibration, or a lost marker) are left out: "
                     "the RMS and max are over the poses that measure them.")
    if result.null_space and any(e.role != "calibration" for e in sets):
        notes.append(f"The calibration data do not determine {null_space_text(result.null_space)}: the "
                     f"model keeps the design's values moved by the least change there, so errors "
                     f"measured in another frame include what these leave open (docs/selfcal.md).")
    if any(e.outputs_before is None for e in sets):
        notes.append("-: not computed (the errors at the design values need the mechanism and the data).")
    return _rms_max_table(f"Errors ({what}):", sets, rows, notes, "output", of_outputs=True)


def constraint_table(result, errors, secondary: bool) -> Table | None:
    """The constraint residuals (what the fit minimises) before and after."""
    if not errors:
        return None
    rows = [(name, channel_unit(result, j),
             [(None if e.before is None else e.before[:, j], e.after[:, j]) for e in errors])
            for j, name in enumerate(result.constraint_names)]
    if any(e.before is None and e.before_overall is not None for e in errors):
        rows.append(("all channels", unit_of(result),
                     [(e.before_overall if e.before is None else None, None) for e in errors]))
    title = ("Constraint residuals (measured - computed; what the fit minimises):" if secondary else
             "Errors (measured - computed):")
    return _rms_max_table(title, errors, rows, first="constraint")


@dataclass(frozen=True)
class Ranking:
    """How the worst poses are chosen: ``rows`` (largest first), ``size`` per pose in ``unit``,
    ``by`` in words, ``on``: ``distance``, ``outputs`` (the columns ``cols``) or ``constraints``."""

    rows: np.ndarray
    size: np.ndarray
    by: str
    unit: str
    on: str
    cols: tuple = ()


def worst_poses(result, e: SetErrors, outputs: Outputs | None, k: int = WORST) -> Ranking:
    """The ``k`` poses of ``e`` with the largest errors after calibration, ranked only by what every
    pose measures: the distance, else the measured outputs, else the constraint residuals (lengths
    before angles)."""
    U = e.outputs
    everywhere = [] if U is None else [j for j in range(U.shape[1]) if np.isfinite(U[:, j]).all()]
    if outputs is not None and outputs.points:        # markers, some maybe lost: the farthest off
        with np.errstate(all="ignore"):
            size = np.fmax.reduce(np.stack([distance(U, c) for c in outputs.points], axis=1), axis=1)
        by, unit, on, cols = "the largest marker's 3-D distance", result.length_unit, "distance", ()
    elif outputs is not None and outputs.position and set(outputs.position) <= set(everywhere):
        size, by, unit, on, cols = (distance(U, outputs.position), "distance", result.length_unit,
                                    "distance", ())
    elif everywhere:
        kind = "length" if any(outputs.kinds[j] == "length" for j in everywhere) else "angle"
        cols = tuple(j for j in everywhere if outputs.kinds[j] == kind)
        size = np.abs(U[:, list(cols)]).max(axis=1)
        names = ", ".join(outputs.names[j] for j in cols)
        by = f"|{names}|" if len(cols) == 1 else f"the largest of |{names}|"
        unit, on = unit_of_kind(result, kind), "outputs"
    else:
        r = e.after
        lengths = [j for j, kind in enumerate(result.constraint_kinds) if kind == "length"]
        cols = tuple(lengths or range(r.shape[1]))
        with np.errstate(all="ignore"):      # a lost marker's readings are NaN: ranked by the others
            size = np.fmax.reduce(np.abs(r[:, list(cols)]), axis=1) if len(r) else np.zeros(0)
        by = "the largest constraint residual" + (" (lengths)" if 0 < len(lengths) < r.shape[1] else "")
        unit, on = (result.length_unit if lengths else unit_of(result)), "constraints"
    order = np.argsort(-np.nan_to_num(size, nan=-np.inf), kind="stable")[:k]
    return Ranking(order, size, by, unit, on, cols)


def worst_pose_table(result, e: SetErrors | None, outputs: Outputs | None, k: int = WORST) -> Table | None:
    """The ``k`` poses with the largest errors after calibration: their measured outputs' errors
    (and distance), or their constraint residuals where no output is measured at every pose."""
    if e is None or len(e.after) == 0:
        return None
    rk = worst_poses(result, e, outputs, k)
    order, U = rk.rows, e.outputs
    cols = [Column("pose")]
    if rk.on == "constraints":
        shown = []
        cols += [Column(n) for n in result.constraint_names]
    else:
        shown = [j for j in range(U.shape[1]) if np.isfinite(U[order, j]).any()]
        cols += [Column(outputs.names[j]) for j in shown]
        cols += [Column("distance")] if rk.on == "distance" else []
    outlier = result.verdict.outliers if result.verdict is not None and e.role == "calibration" else None
    flag = outlier is not None and bool(outlier[order].any())
    if flag:
        cols.append(Column("outlier", align="left"))
    t = Table(cols, title=f"Worst poses after calibration (by {rk.by}; {e.role} data):", css="worst")
    for i in order:
        if rk.on == "constraints":
            cells = [quantity(e.after[i, j], channel_unit(result, j)) for j in range(e.after.shape[1])]
        else:
            cells = [quantity(U[i, j], unit_of_kind(result, outputs.kinds[j])) for j in shown]
            cells += [quantity(rk.size[i], rk.unit)] if rk.on == "distance" else []
        if flag:
            cells.append(("outlier", "strong") if outlier[i] else "")
        t.add(str(e.pose[i]), *cells)
    return t


def headline(result, errors, outputs: Outputs | None) -> list:
    """One sentence as ``[(text, emphasised)]``: the held-out (else the calibration) data's measured
    outputs before and after; where no output is measured, the constraint residuals and the
    predicted positioning error.  Empty where there is nothing to say."""
    view = next((e for e in errors if e.role == "validation" and e.measures_outputs), None) or \
        next((e for e in errors if e.measures_outputs), None)
    if view is not None:
        if view.outputs_before is None:
            return []
        pos = list(outputs.position)
        if outputs.points:                 # each marker's 3-D distance, over the poses measuring it
            what, unit = f"3-D distance RMS of the {len(outputs.points)} markers", result.length_unit
            b, a = (np.concatenate([distance(U, cols) for cols in outputs.points])
                    for U in (view.outputs_before, view.outputs))
        elif pos and np.isfinite(view.outputs[:, pos]).all(axis=1).any():
            what, unit = "distance RMS", result.length_unit
            b, a = distance(view.outputs_before, pos), distance(view.outputs, pos)
        else:
            seen = [j for j in range(len(outputs.names)) if np.isfinite(view.outputs[:, j]).any()]
            kind = "length" if any(outputs.kinds[j] == "length" for j in seen) else "angle"
            cols = [j for j in seen if outputs.kinds[j] == kind]
            what, unit = f"RMS of {', '.join(outputs.names[j] for j in cols)}", unit_of_kind(result, kind)
            b, a = view.outputs_before[:, cols], view.outputs[:, cols]
        (rb, _), (ra, _) = rms_max(b.ravel()), rms_max(a.ravel())
        frames = " (in the instrument's frames, which these data leave open: see below)" \
            if view.role != "calibration" and result.null_space else ""
        return [(f"{_set_label(view, True).capitalize().replace(' (', ' data (', 1)}, {what}: ", False),
                (quantity(rb, unit), True), (" at the design values, ", False), (quantity(ra, unit), True),
                (f" after calibration{frames}.", False)]
    cal = next((e for e in errors if e.role == "calibration"), None)
    lengths = [j for j, k in enumerate(result.constraint_kinds) if k == "length"]
    if cal is None or cal.before is None or not lengths:
        return []
    (rb, _), (ra, _) = rms_max(cal.before[:, lengths].ravel()), rms_max(cal.after[:, lengths].ravel())
    u = result.length_unit
    # Only self-calibration data measure no output; otherwise the outputs' errors were not computed.
    lead = ("No output is measured (self-calibration): the constraint residuals are "
            if result.outputs is not None else "The constraint residuals are ")
    out = [(lead, False),
           (quantity(rb, u), True), (" RMS at the design values, ", False), (quantity(ra, u), True),
           (" after calibration", False)]
    a = result.accuracy
    if a is not None and np.isfinite(a.calibrated):
        out += [("; the calibrated model's positioning error is predicted to be ", False),
                (quantity(a.calibrated, a.unit), True), (" RMS", False)]
    return out + [(".", False)]


def headline_text(parts) -> str:
    return "".join(t for t, _ in parts)

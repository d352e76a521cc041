"""The calibration's part of the printed report, as a machine-tool engineer reads it.

Small errors are printed in µm and µrad (:func:`mechcal.core.units.small_error`);
the errors of every data set before and after the calibration stand in one
table, per channel and as a distance (the length of each pose's error vector:
planar or 3-D, where the residual channels are the coordinates of a measured
point); the worst poses follow, then the iterations, the condition numbers and
what they mean, and the parameters.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass

import numpy as np

from ...core.uncertainty import null_space_text
from ...core.units import small_error, small_length

#: Poses listed as the worst after calibration.
WORST = 5


def _fmt(x, width=12):
    if not np.isfinite(x):
        return f"{'-':>{width}}"
    return f"{x:>{width}.6g}"


def unit_of(result) -> str:
    """The unit the residuals are reported in (length, or length / angle)."""
    lu = result.length_unit
    return lu if set(result.constraint_kinds) == {"length"} else f"{lu} / {result.angle_unit}"


def channel_unit(result, j: int) -> str:
    """The data's unit of residual channel ``j``."""
    return result.length_unit if result.constraint_kinds[j] == "length" else result.angle_unit


def error_text(value, unit: str) -> str:
    """A small error in µm or µrad (``-`` where not a number)."""
    return small_error(float(value), unit) if np.isfinite(value) else "-"


@dataclass(frozen=True)
class SetErrors:
    """The residuals of one data set before and after the calibration (the data's units).

    Attributes
    ----------
    role : str
        ``calibration``, ``selection`` or ``validation``.
    pose : ndarray (n,)
    after : ndarray (n, m)
        At the solution (the selected variant where the subspace stage chose one).
    before : ndarray (n, m) or None
        At the design (start) values; None where it was not computed.
    before_overall : (float, float) or None
        RMS and max over every channel at the design values, where ``before``
        is missing (the first iteration of the calibration).
    """

    role: str
    pose: np.ndarray
    after: np.ndarray
    before: np.ndarray | None = None
    before_overall: tuple | None = None


def distance(residual: np.ndarray, columns) -> np.ndarray:
    """The length of each pose's error vector over ``columns`` ``(n,)``."""
    return np.sqrt(np.sum(residual[:, list(columns)] ** 2, axis=1))


def distance_label(columns) -> str:
    return {2: "planar", 3: "3-D"}.get(len(columns), f"{len(columns)}-D")


def rms_max(x):
    x = x[np.isfinite(x)]
    return (float(np.sqrt(np.mean(x**2))), float(np.abs(x).max())) if x.size else (np.nan, np.nan)


def error_rows(result, errors, columns) -> list:
    """``[(label, unit, [(rms, max) per set and state])]``: per channel, then the distance."""
    rows = []
    states = [(e, which) for e in errors for which in ("before", "after")]
    for j, name in enumerate(result.constraint_names):
        cells = [rms_max(getattr(e, which)[:, j]) if getattr(e, which) is not None else (np.nan, np.nan)
                 for e, which in states]
        rows.append((name, channel_unit(result, j), cells))
    if columns:
        cells = [rms_max(distance(getattr(e, which), columns)) if getattr(e, which) is not None
                 else (np.nan, np.nan) for e, which in states]
        rows.append((f"distance ({distance_label(columns)})", result.length_unit, cells))
    if any(e.before is None and e.before_overall is not None for e in errors):
        cells = [e.before_overall if which == "before" and e.before is None and e.before_overall
                 else (np.nan, np.nan) for e, which in states]
        rows.append(("all channels", unit_of(result), cells))
    return rows


def error_table_lines(result, errors, columns) -> list[str]:
    """Every data set's errors before and after calibration, RMS and max side by side."""
    if not errors:
        return []
    w, first = 10, 21
    what = "measured - computed"
    if columns:
        names = ", ".join(result.constraint_names[j] for j in columns)
        what += f"; distance: the length of the {distance_label(columns)} error vector ({names}) of each pose"
    out = [f"Errors ({what}):"] + [(" " * first + line).rstrip() for line in (
        "".join(f"{f'{e.role} ({len(e.pose)} poses)':<{4 * w}}" for e in errors),
        "".join(f"{s:<{2 * w}}" for _ in errors for s in ("before", "after")),
        "".join(f"{s:<{w}}" for _ in errors for s in ("RMS", "max", "RMS", "max")))]
    for label, unit, cells in error_rows(result, errors, columns):
        text = "".join(f"{error_text(v, unit) if ' / ' not in unit else _num(v):<{w}}"
                       for cell in cells for v in cell)
        out.append(f"  {label:<{first - 2}}" + text.rstrip())
    return out


def _num(v) -> str:
    return f"{v:.4g}" if np.isfinite(v) else "-"


def worst_poses(result, columns, k: int = WORST):
    """``(rows, size, by)``: the ``k`` rows of the calibration data with the largest errors after
    calibration, by distance (else by the largest length channel, else the largest channel)."""
    r = result.residual
    if columns:
        size, by = distance(r, columns), "distance"
    else:
        lengths = [j for j, kind in enumerate(result.constraint_kinds) if kind == "length"]
        size = np.abs(r[:, lengths] if lengths else r).max(axis=1) if len(r) else np.zeros(0)
        by = "largest length channel" if lengths else "largest channel"
    order = np.argsort(-np.nan_to_num(size, nan=-np.inf), kind="stable")[:k]
    return order, size, by


def worst_pose_lines(result, columns, k: int = WORST) -> list[str]:
    """The ``k`` poses with the largest errors after calibration."""
    r = result.residual
    if len(r) == 0:
        return []
    order, size, by = worst_poses(result, columns, k)
    w = 11
    head = f"  {'pose':>8}" + "".join(f"{n:>{w}}" for n in result.constraint_names)
    head += f"{'distance':>{w}}" if columns else ""
    out = [f"Worst poses after calibration (by {by}; calibration data):", head]
    outlier = result.verdict.outliers if result.verdict is not None else np.zeros(len(r), bool)
    for i in order:
        row = f"  {result.pose[i]!s:>8}" + "".join(
            f"{error_text(r[i, j], channel_unit(result, j)):>{w}}" for j in range(r.shape[1]))
        if columns:
            row += f"{error_text(size[i], result.length_unit):>{w}}"
        out.append(row + ("   outlier" if outlier[i] else ""))
    return out


def iteration_lines(result) -> list[str]:
    r = result
    small = set(r.constraint_kinds) == {"length"}
    out = [f"Iterations (residual = measured - computed{'' if small else ', ' + unit_of(r)}):",
           f"  {'iteration':>9} {'rms':>12} {'max':>12}"]
    for i, (rms, mx) in enumerate(zip(r.residual_rms, r.residual_max)):
        cells = (f"{error_text(rms, r.length_unit):>12} {error_text(mx, r.length_unit):>12}" if small
                 else f"{_fmt(rms)} {_fmt(mx)}")
        out.append(f"  {i:>9} {cells}")
    out.append(f"Stop: {r.message} (status {int(r.status)}, {r.n_iterations} iterations, "
               f"{r.nfev} evaluations)")
    return out


def condition_lines(result, wrap: bool = True) -> list[str]:
    """The condition numbers and what they mean (the meaning wrapped for a terminal)."""
    r = result
    c = r.calibrability
    sv = r.singular_values[-1]
    out = ["Singular values of JᵀJ at the solution (unit-norm columns of J):",
           "  " + "  ".join(f"{s:.3g}" for s in sv),
           f"Calibrability C = cond(JᵀJ): {c['own_units']:.3g} in the parameters' units "
           f"({', '.join(sorted(set(r.parameter_units)))}), {c['si']:.3g} in m and rad, "
           f"{c['scaled']:.3g} with unit-norm columns"]
    if np.isfinite(c["scaled"]) and c["scaled"] > 0:
        root = np.sqrt(c["scaled"])
        root = f"{root:.0f}" if 100 <= root < 1e7 else f"{root:.3g}"
        meaning = (
            f"meaning: with unit-norm columns √C = cond(J) = {root}: the data determine the weakest "
            f"combination of parameters {root} times less well than the strongest (smaller is better; "
            f"the weak combinations are the last singular vectors). C in m and rad compares designs "
            f"and pose sets (the paper's convention); C in the parameters' own units depends on the "
            f"choice of units.")
        out += (textwrap.wrap(meaning, 100, initial_indent="  ", subsequent_indent="    ") if wrap
                else ["  " + meaning])
    nulls = "" if not r.null_space else "; not determined by the data: " + null_space_text(r.null_space)
    out.append(f"Rank {r.rank} of {int(r.free.sum())}{nulls}")
    return out


def header_lines(result) -> list[str]:
    """The verdict first, then what was fitted."""
    r = result
    n = len(r.pose)
    n_eq = r.n_equations or r.residual.size
    out = [] if r.verdict is None else [f"Verdict: {r.verdict.text()}"]
    out.append(f"mechcal {r.provenance.get('mechcal_version', '')}: {r.mechanism}, "
               f"{r.provenance.get('data_source', '')} ({n} poses, {n_eq} equations), "
               f"{int(r.free.sum())} of {len(r.free)} parameters free")
    if r.outputs is not None:
        est = np.isfinite(r.outputs.value).any(axis=1)
        out.append(f"Self-calibration: the unmeasured outputs of {int(est.sum())} of {n} poses are "
                   f"estimated with the parameters (v_estimated in results.nc)")
    if r.loss is not None and not r.loss.linear:
        out.append(f"Robust fit: loss {r.loss.name}, scale {r.loss.c:.4g} (whitened units); "
                   f"{int(np.sum(r.weights < 0.5))} pose(s) weighted below 0.5")
    return out


def report_lines(result, correlation_threshold: float = 0.9, errors=(), columns=()) -> list[str]:
    """The calibration's lines of the report.

    Parameters
    ----------
    correlation_threshold : float
        Correlations whose magnitude exceeds this are listed.
    errors : sequence of SetErrors
        The data sets' errors before and after (the calibration data first).
    columns : sequence of int
        The residual channels that are the coordinates of a measured point
        (their vector's length is the distance); empty where there are none.
    """
    r = result
    out = header_lines(r)
    if errors:
        out += [""] + error_table_lines(r, errors, columns)
    out += worst_pose_lines(r, columns)
    if r.accuracy is not None:
        a = r.accuracy
        nominal = ("" if not np.isfinite(a.nominal)
                   else f" (the nominal design: {small_length(a.nominal, a.unit)})")
        out.append(f"Predicted positioning error at the calibration poses: "
                   f"{small_length(a.calibrated, a.unit)} RMS{nominal}")
    if r.identifiability is not None:
        out += ["", r.identifiability.text()]
    out += [""] + iteration_lines(r) + [""] + condition_lines(r)
    scale = "dimensionless: residuals whitened by sigma" if r.weighted else unit_of(r)
    out.append(f"Residual standard deviation {r.sigma_hat:.4g} ({scale}), {r.dof} degrees of freedom")
    out += [""] + parameter_lines(r, correlation_threshold)
    if r.invariants is not None:
        out += invariant_lines(r.invariants)
    return out


def parameter_lines(result, correlation_threshold: float = 0.9) -> list[str]:
    """The parameter table (change and standard error in µm / µrad) and the strong correlations."""
    r = result
    out = ["Parameters (standard errors from the residual variance and (JᵀJ)⁻¹):",
           f"  {'name':<10} {'unit':<5} {'nominal':>14} {'identified':>16} {'change':>12} {'std error':>12}"]
    for name, nom, val, ch, se, u, note in r.parameter_table():
        se_txt = error_text(se, u) if note == "" else "-"
        line = f"  {name:<10} {u:<5} {nom:>14.8g} {val:>16.10g} {error_text(ch, u):>12} {se_txt:>12}"
        out.append(line + (f"   ({note})" if note else ""))
    corr = r.correlation
    p = len(r.parameter_names)
    pairs = [(abs(corr[i, j]), r.parameter_names[i], r.parameter_names[j], corr[i, j])
             for i in range(p) for j in range(i + 1, p)
             if np.isfinite(corr[i, j]) and abs(corr[i, j]) > correlation_threshold]
    if pairs:
        out.append(f"Correlations above {correlation_threshold:g}: "
                   + ", ".join(f"{a}~{b} {c:+.3f}" for _, a, b, c in sorted(pairs, reverse=True)))
    return out


def invariant_lines(inv) -> list[str]:
    """The gauge-invariant quantities, value ± standard error."""
    out = ["", "Gauge-invariant quantities (estimable whatever the gauge):",
           f"  {'name':<14} {'unit':<5} {'value':>16} {'std error':>12}"]
    for name, value, se, unit, note in zip(inv.names, inv.values, inv.std_error, inv.units, inv.notes):
        se_txt = error_text(se, unit) if not note else "-"
        out.append(f"  {name:<14} {unit:<5} {value:>16.10g} {se_txt:>12}" + (f"   ({note})" if note else ""))
    return out

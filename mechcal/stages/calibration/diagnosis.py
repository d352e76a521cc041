"""Why a fit fails: cheap hypotheses about the data, each tried at the start values.

When a calibration cannot explain its data, the likely causes are few and
each can be tried without a fit: the residuals at the start values (the
design, or where the calibration started) are evaluated with the hypothesis
applied, and a hypothesis that makes them ``IMPROVEMENT`` times smaller is
named:

* two columns of the same kind swapped (outputs, or inputs);
* lengths (or angles) in another unit than declared (a factor of 1000, 10⁶,
  or degrees for radians);
* another value of a mechanism option with a few choices (the Trijoint's
  ``assembly_mode``);

and the poses with the largest residuals after the fit are listed.
"""

from __future__ import annotations

import itertools
import math
import typing
from dataclasses import replace

import numpy as np

from ...core.common import median
from ...core.data import extent
from ...core.verdict import FAIL_SCALE
from ...errors import GrossError, UserError, describe_rows
from ...io.designs import check_options, option_names

#: A hypothesis is named when it makes the residuals at the start values this many times smaller ...
IMPROVEMENT = 10.0
#: ... and below this fraction of the extent of the measured lengths.
EXPLAINED = 0.05
_SCALES = {"length": (1e3, 1e-3, 1e6, 1e-6), "angle": (math.pi / 180, 180 / math.pi)}


def _rms(mech, d, S, V) -> float:
    """RMS of the constraints at ``d``; inf unless most poses are in the model's domain."""
    try:
        with np.errstate(all="ignore"):
            f, outside = mech.evaluate_f(d, S, V)
    except (UserError, ValueError, FloatingPointError, np.linalg.LinAlgError):
        return float("inf")
    ok = ~mech.poses_outside(f, outside)
    if ok.sum() < 0.5 * len(ok):
        return float("inf")
    f = f[ok]
    return float(np.sqrt(np.mean(f * f)))


def likely_causes(mechanism, data, result=None, d=None) -> tuple[str, ...]:
    """Hypotheses that explain the data much better at the start values ``d`` (default: the
    result's start, else the design), in words.

    Of several, only those within ``IMPROVEMENT`` of the best are named.
    """
    if d is None:
        d = mechanism.nominal if result is None else result.d_start
    causes = _hypotheses(mechanism, data, d)
    if causes:
        best = min(r for r, _ in causes)
        causes = [(r, t) for r, t in causes if r <= IMPROVEMENT * best]
    out = [t for _, t in sorted(causes, key=lambda c: c[0])]
    # Poses only where a converged fit points at them (outlying poses); residuals spread over
    # every pose point at the model; an unconverged fit's residuals are the solver's, not the data's.
    if result is not None and result.success:
        verdict = result.verdict
        outlying = np.flatnonzero(np.asarray(verdict.outliers, bool)) if verdict else []
        # Outlying poses mean something where the rest fit (a robust scale short of gross misfit).
        gross = verdict is not None and verdict.weighted and verdict.scale > FAIL_SCALE
        if gross and not out:
            out.append(f"every pose far off (residuals {verdict.scale:.3g} times the stated sigma, robust "
                       f"scale): a local minimum far from the machine, or a model that does not fit it "
                       f"(a start closer to the machine: solver: {{initial: auto}} where the mechanism "
                       f"declares frames, or d0)")
        elif len(outlying):
            per_pose = np.abs(result.residual).max(axis=1)
            worst = outlying[np.argsort(-per_pose[outlying])][:5]
            out.append(f"the worst poses after the fit: {describe_rows(data.pose[worst])} (up to "
                       f"{per_pose[worst[0]]:.4g} {data.length_unit})")
        elif not out:
            fixed = "" if result.identifiability is None else (
                ", or parameters fixed as not identifiable at the start that this machine needs "
                "(they are identifiable where the machine is: try another start or free them)")
            out.append("residuals spread over every pose, none outlying: errors the model lacks" + fixed)
    return tuple(out)


def _hypotheses(mechanism, data, d) -> list:
    """``[(relative rms, text)]`` of the hypotheses that explain the data at ``d`` (the start values).

    Residuals are compared relative to the extent of the measured lengths of
    the data as the hypothesis has them (so that shrinking every length is no
    explanation): a hypothesis must bring them below ``EXPLAINED`` of it and
    ``IMPROVEMENT`` times below what they are.
    """
    at = _values(mechanism, d)
    size = extent(mechanism, data, data_units=False)
    base = _rms(mechanism, d, data.S, data.V) / size     # inf where no pose is in the domain
    out = []
    if not base > 0 or not np.isfinite(size):
        return []
    units = f" in {mechanism.length_unit}" + (f" and {mechanism.angle_unit}"
                                              if "angle" in mechanism.constraint_kinds else "")

    def tried(S, V, text):
        rms = _rms(mechanism, d, S, V)
        rel = rms / extent(mechanism, replace(data, S=S, V=V), data_units=False)
        if np.isfinite(rel) and rel <= EXPLAINED and rel * IMPROVEMENT < base:
            now = "" if not np.isfinite(base) else f"{base * size:.4g} RMS now, "
            out.append((rel, f"{text} (the residuals at {at} are {now}{rms:.4g} RMS{units} "
                             f"with it)"))

    S, V = data.S, data.V
    for names, kinds, which in ((mechanism.output_names, mechanism.output_kinds, "V"),
                                (mechanism.input_names, mechanism.input_kinds, "S")):
        for a, b in itertools.combinations(range(len(names)), 2):
            if kinds[a] != kinds[b] or names[a] in data.unmeasured or names[b] in data.unmeasured:
                continue
            X = (V if which == "V" else S).copy()
            X[:, [a, b]] = X[:, [b, a]]
            tried(*((S, X) if which == "V" else (X, V)), f"columns {names[a]!r} and {names[b]!r} swapped?")
    for kind, factors in _SCALES.items():
        declared = data.length_unit if kind == "length" else data.angle_unit
        for k in factors:
            sv = np.where(np.array(mechanism.input_kinds) == kind, k, 1.0)
            vv = np.where(np.array(mechanism.output_kinds) == kind, k, 1.0)
            tried(S * sv, V * vv, f"{kind}s in another unit than the declared {declared!r}? (values "
                                  f"{1 / k:g} times too large)")
    for name, value, other in _option_variants(mechanism):
        rms = _rms(other, other.nominal, S, V)
        rel = rms / size
        if np.isfinite(rel) and rel <= EXPLAINED and rel * IMPROVEMENT < base:
            now = "" if not np.isfinite(base) else f"{base * size:.4g} RMS now, "
            out.append((rel, f"{name}: {value!r} instead of {mechanism.design.options.get(name)!r}? "
                             f"(the residuals at {at} are {now}{rms:.4g} RMS{units} with it)"))
    return out


def _values(mechanism, d) -> str:
    """``'the design values'`` or ``'the start values'``: where the residuals were evaluated."""
    return "the design values" if d is None or np.array_equal(d, mechanism.nominal) else "the start values"


def _option_variants(mechanism):
    """``(option, value, mechanism)`` for the other values of options with a few choices."""
    cls = type(mechanism)
    model = cls.options_model
    for name in option_names(cls):
        choices = typing.get_args(model.model_fields[name].annotation)
        if not choices or len(choices) > 8 or not all(isinstance(c, (int, str)) for c in choices):
            continue
        for value in choices:
            if value == mechanism.design.options.get(name):
                continue
            try:
                other = cls(check_options(cls, mechanism.design, {name: value}))
            except Exception:  # noqa: BLE001 - a variant that does not build is no cause
                continue
            # An option that changes what is measured (an arm's ``measure``) reads other data.
            if (other.input_names, other.output_names) == (mechanism.input_names,
                                                           mechanism.output_names):
                yield name, value, other


#: A median pose residual at the start values above this fraction of the extent of the
#: measured lengths makes every pose suspect; a hypothesis that explains it is an error.
ALL_OFF_FRACTION = 0.2


def every_pose_off(mechanism, data, residual, d=None) -> None:
    """Raise where every pose is far off at the start values ``d`` (default: the design) and a
    hypothesis explains why.

    Far off: the median pose residual (length constraints) above
    ``ALL_OFF_FRACTION`` of the extent of the measured lengths.  Only with a
    cause found (columns swapped, units, an option) is it refused before the
    fit: a design merely far from the machine is the fit's to correct.
    """
    lengths = [j for j, k in enumerate(mechanism.constraint_kinds) if k == "length"]
    size = extent(mechanism, data, data_units=False)     # the residual is in the mechanism's units
    if not lengths or residual.shape[0] < 3 or not (np.isfinite(size) and size > 0):
        return
    med = median(np.abs(residual[:, lengths]).max(axis=1))
    if med <= ALL_OFF_FRACTION * size:
        return
    causes = likely_causes(mechanism, data, d=d)
    if causes:
        raise GrossError(f"every pose is far off at {_values(mechanism, d)} (median residual {med:.4g} "
                         f"{mechanism.length_unit}, {100 * med / size:.0f}% of the extent of the measured "
                         f"lengths); likely causes: {'; '.join(causes)}", data.source, every=True)


def explain_error(exc, mechanism, data, d=None):
    """``exc`` (a UserError found at the start values ``d``) with the likely causes appended."""
    causes = likely_causes(mechanism, data, d=d)
    if not causes:
        return exc
    return exc._copy(bare_message=f"{exc.bare_message}; likely causes: {'; '.join(causes)}")


def with_causes(result, mechanism, data):
    """``result`` with the likely causes in its verdict, where the verdict fails."""
    if result.verdict is None or result.verdict.code != "fails":
        return result
    causes = likely_causes(mechanism, data, result)
    return replace(result, verdict=replace(result.verdict, causes=causes))


__all__ = ["likely_causes", "with_causes", "explain_error", "every_pose_off", "IMPROVEMENT"]

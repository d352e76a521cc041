"""Gaussian priors on the corrections: small data sets made well-posed by what the design already says.

``parameters: {prior: {sigma: {NAME or glob: VALUE}}}`` states that parameter
``NAME`` is its design value give or take ``VALUE`` (one standard deviation,
in the mechanism's units or with a unit: ``1mm``, ``0.5deg``).  Each prior is
one pseudo-equation ``(d_j - d_design_j) / σ_j`` beside the data's: the fit is
the maximum a posteriori estimate, and the prior counts in the degrees of
freedom, the rank and the covariance like any equation.  An exact name wins
over a glob (``*_offset``); among globs the first listed that matches.
"""

from __future__ import annotations

import fnmatch
import math

import numpy as np

from ..errors import UserError
from . import units as _units
from .common import lapack, upper_mask

#: A prior this tight (relative to the parameter's design value, or absolute below 1) would pin a
#: parameter to rounding: the smallest sigma accepted.
MIN_SIGMA = 1e-12


def prior_sigmas(mechanism, spec) -> np.ndarray | None:
    """``(p,)`` standard deviations of the priors in the mechanism's units (NaN: no prior), or None.

    ``spec``: ``{name or glob: number or quantity}``; names are checked (an
    unknown name, a glob that matches nothing, a value that is not a positive
    finite quantity of the parameter's kind is a :class:`UserError` keyed
    ``prior.sigma.NAME``).
    """
    if not spec:
        return None
    names = list(mechanism.parameter_names)
    kinds = dict(zip(names, mechanism.parameter_kinds))
    out = np.full(len(names), np.nan)
    exact = [k for k in spec if not any(c in k for c in "*?[")]
    globs = [k for k in spec if k not in exact]
    for key in exact:
        if key not in kinds:
            raise UserError(f"unknown parameter {key!r} (a name of the mechanism, or a glob like "
                            f"'*_offset')", key=f"prior.sigma.{key}")
    for key in globs:
        if not fnmatch.filter(names, key):
            raise UserError(f"the pattern {key!r} matches no parameter", key=f"prior.sigma.{key}")
    for j, name in enumerate(names):
        key = name if name in exact else next((g for g in globs if fnmatch.fnmatchcase(name, g)), None)
        if key is None:
            continue
        kind = kinds[name]
        unit = mechanism.length_unit if kind == "length" else mechanism.angle_unit
        try:
            value = _units.quantity(spec[key], kind, unit, None, unit_required=False)
        except UserError as exc:
            raise UserError(exc.bare_message, key=f"prior.sigma.{key}") from None
        if not (math.isfinite(value) and value >= MIN_SIGMA):
            raise UserError(f"a prior's sigma must be a positive {kind} (at least {MIN_SIGMA:g} {unit}), "
                            f"got {spec[key]!r}", key=f"prior.sigma.{key}")
        out[j] = value
    return out


def stack_prior_rows(R, columns, weights, residuals) -> np.ndarray:
    """The triangular factor of ``[J | F]`` (``R``, ``(k, k)`` with ``k = pf + 1``) and the priors'
    rows ``weights_i e_{columns_i}`` with right-hand side ``residuals``, factored together."""
    k, kp = R.shape[0], len(columns)
    A = np.zeros((k + kp, k), order="F")
    A[:k] = R
    A[k + np.arange(kp), columns] = weights
    A[k:, k - 1] = residuals
    qr = lapack().dgeqrf(A, overwrite_a=True)[0]
    return qr[:k] * upper_mask(k, k)


__all__ = ["prior_sigmas", "stack_prior_rows"]

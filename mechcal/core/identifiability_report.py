"""What the identifiability analysis reports: the kept and fixed parameters and why."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from .uncertainty import combination_text


def terms(coef, names) -> str:
    """``combination_text`` with magnitude-aware rounding (coefficients may mix units)."""
    c = np.where(np.abs(coef) > 0, coef, 0.0)
    return combination_text(c, names, tol=1e-300)


@dataclass(frozen=True, eq=False)
class FixedParameter:
    """Why one parameter was fixed.

    Attributes
    ----------
    name : str
    acts_as : str
        Its column as a combination of the kept parameters' columns, e.g.
        ``"d3 ≡ d2"`` or ``"theta6 ≡ 20 tool_x + 40 tool_y"`` (coefficients in the
        parameters' own units): changing it changes every measurement as that
        combination of changes of kept parameters would.  ``"no effect on the
        measurements"`` for a parameter whose column is zero.
    null_direction : str
        The direction of parameter space it spans that the data cannot see,
        e.g. ``"d2 - d3"`` (largest coefficient 1, first coefficient positive).
    coefficients : ndarray (p,)
        Own-unit coefficients ``c`` with ``J_name = sum_k c_k J_k`` over the kept ``k``.
    residual : float
        Part of its (unit-norm) column not explained by the kept ones: rounding
        for an exact redundancy.
    """

    name: str
    coefficients: np.ndarray
    residual: float
    names: tuple = ()
    live: bool = True

    @functools.cached_property
    def acts_as(self) -> str:
        if not self.live:
            return "no effect on the measurements"
        return f"{self.name} ≡ {terms(self.coefficients, self.names)}"

    @functools.cached_property
    def null_direction(self) -> str:
        if not self.live:
            return self.name
        null = -self.coefficients                         # e_j - sum_k c_k e_k, own units,
        null[self.names.index(self.name)] = 1.0           # largest coefficient 1, first positive
        null = null / np.abs(null).max()
        null *= np.sign(null[np.flatnonzero(null)[0]])
        return terms(null, self.names)


@dataclass(frozen=True, eq=False)
class IdentifiabilityReport:
    """What :func:`identifiable_subset` found.

    Attributes
    ----------
    parameter_names : tuple of str
        All ``p`` parameters.
    free : ndarray of bool (p,)
        The candidates (parameters asked to be free).
    kept : ndarray of bool (p,)
        The maximal identifiable subset: calibrate these (``free=report.kept_names``).
    rank : int
        Numerical rank of the scaled Jacobian of the candidates (= ``kept.sum()``), from the
        diagonal of the pivoted QR by the rules of :mod:`mechcal.core.rank`.
    fixed : tuple of str
        Candidates fixed because the data do not determine them, in parameter order.
    details : tuple of FixedParameter
        Why each was fixed (same order as ``fixed``; solved when first asked for).
    absorbed : dict of str to str
        For each kept parameter that absorbs fixed ones, the combination it
        then estimates, e.g. ``{"d2": "d2 + d3 + d4"}``.
    scaled_R : ndarray (n_free, n_free)
        The triangular factor of the Jacobian of the candidates, columns of unit norm.
    singular_values : ndarray (n_free,)
        Its singular values, descending (computed when first asked for).
    pivots : ndarray of int
        Indices (into all parameters) of the candidates in the order the pivoted QR took
        them (``pivot_order``: their names).
    pivot_diagonal : ndarray (n_free,)
        ``|R_kk| / |R_00|`` of the pivoted QR, in pivot order.
    kept_singular_values : ndarray (rank,)
        Singular values of the scaled Jacobian of the kept parameters.
    kept_condition : float
        Their ratio largest / smallest (finite: the kept set has full rank).
    gap : float
        ``sigma[rank - 1] / sigma[rank]``: how clearly the identifiable part stands
        above the rest (inf at full rank or exact zeros); exact redundancies give
        gaps of 1e10 and more.
    rcond : float
        The tolerance used (relative to the largest singular value).
    d : ndarray (p,)
        Where the model was linearised.
    method : str
        ``"pivoted QR"`` or ``"singular vectors"`` (the fallback).
    """

    parameter_names: tuple
    free: np.ndarray
    kept: np.ndarray
    rank: int
    fixed: tuple
    explain: object
    scaled_R: np.ndarray
    pivots: np.ndarray
    pivot_diagonal: np.ndarray
    kept_singular_values: np.ndarray
    kept_condition: float
    rcond: float
    d: np.ndarray
    method: str = "pivoted QR"
    notes: tuple = field(default_factory=tuple)
    rank_text: str = ""

    @property
    def pivot_order(self) -> tuple:
        """Candidates in the order the pivoted QR took them."""
        return tuple(self.parameter_names[j] for j in self.pivots)

    @functools.cached_property
    def singular_values(self) -> np.ndarray:
        """Singular values of the scaled Jacobian of the candidates, descending."""
        return np.linalg.svd(self.scaled_R, compute_uv=False)

    @functools.cached_property
    def gap(self) -> float:
        """``sigma[rank - 1] / sigma[rank]``: how clearly the identifiable part stands above the rest."""
        sv, r = self.singular_values, self.rank
        return float(sv[r - 1] / sv[r]) if 0 < r < sv.size and sv[r] > 0 else float("inf")

    @functools.cached_property
    def details(self) -> tuple:
        """Why each fixed parameter was fixed (FixedParameter, in the order of ``fixed``)."""
        return self.explain()

    @functools.cached_property
    def absorbed(self) -> dict:
        """For each kept parameter that absorbs fixed ones, the combination it then estimates."""
        names = self.parameter_names
        out = {}
        for k in np.flatnonzero(self.kept):
            coef = np.zeros(len(names))
            for f in self.details:
                if f.live and f.coefficients[k] != 0:
                    coef[names.index(f.name)] = f.coefficients[k]
            if coef.any():
                coef[k] = 1.0
                out[names[k]] = terms(coef, names)
        return out

    @property
    def kept_names(self) -> list:
        return [n for n, k in zip(self.parameter_names, self.kept) if k]

    @property
    def n_free(self) -> int:
        return int(self.free.sum())

    def detail(self, name: str) -> FixedParameter:
        for item in self.details:
            if item.name == name:
                return item
        raise KeyError(name)

    def as_dict(self) -> dict:
        """Plain values (for YAML/JSON and ``Result.extra``)."""
        return {
            "rank": int(self.rank), "n_free": self.n_free,
            "kept": self.kept_names, "fixed": list(self.fixed),
            "why": {f.name: {"acts_as": f.acts_as, "null_direction": f.null_direction}
                    for f in self.details},
            "absorbed": dict(self.absorbed),
            "singular_values": [float(s) for s in self.singular_values],
            "kept_condition": float(self.kept_condition), "gap": float(self.gap),
            "rcond": float(self.rcond), "method": self.method,
        }

    def text(self) -> str:
        """A readable summary."""
        sv = self.singular_values
        rel = sv / sv[0] if sv.size and sv[0] > 0 else sv
        out = [f"Identifiability: rank {self.rank} of {self.n_free} candidate parameters "
               f"(scaled Jacobian, rcond {self.rcond:g}, {self.method})"]
        out.append("  singular values / largest: " + " ".join(f"{s:.2g}" for s in rel))
        gap = "inf" if not np.isfinite(self.gap) else f"{self.gap:.3g}"
        out.append(f"  gap at the rank: {gap}; kept set: condition {self.kept_condition:.3g}")
        if not self.fixed:
            out.append("  every candidate is identifiable")
        else:
            out.append(f"  fixed at their start values ({len(self.fixed)}):")
            width = max(len(n) for n in self.fixed)
            for f in self.details:
                out.append(f"    {f.name:<{width}}  {f.acts_as}   (null direction {f.null_direction})")
        if self.absorbed:
            out.append("  so the kept parameters estimate:")
            for k, txt in self.absorbed.items():
                out.append(f"    {k}: {txt}")
        for note in self.notes:
            out.append(f"  note: {note}")
        return "\n".join(out)

    def __str__(self) -> str:
        return self.text()


@dataclass(frozen=True)
class RankInfo:
    """Numerical rank of a set of free parameters (see :func:`scaled_rank`)."""

    rank: int
    size: int
    singular_values: np.ndarray
    condition: float

    @property
    def full(self) -> bool:
        return self.rank == self.size


__all__ = ["FixedParameter", "IdentifiabilityReport", "RankInfo"]

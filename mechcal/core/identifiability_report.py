"""What the identifiability analysis reports: the kept and fixed parameters and why."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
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
    acts_as: str
    null_direction: str
    coefficients: np.ndarray
    residual: float


@dataclass(frozen=True)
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
        Numerical rank of the scaled Jacobian of the candidates (= ``kept.sum()``).
    fixed : tuple of str
        Candidates fixed because the data do not determine them, in parameter order.
    details : tuple of FixedParameter
        Why each was fixed (same order as ``fixed``).
    absorbed : dict of str to str
        For each kept parameter that absorbs fixed ones, the combination it
        then estimates, e.g. ``{"d2": "d2 + d3 + d4"}``.
    singular_values : ndarray (n_free,)
        Singular values of the scaled Jacobian of the candidates, descending.
    pivot_order : tuple of str
        Candidates in the order the pivoted QR took them.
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
    details: tuple
    absorbed: dict
    singular_values: np.ndarray
    pivot_order: tuple
    pivot_diagonal: np.ndarray
    kept_singular_values: np.ndarray
    kept_condition: float
    gap: float
    rcond: float
    d: np.ndarray
    method: str = "pivoted QR"
    notes: tuple = field(default_factory=tuple)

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

"""The numerical rank of a scaled Jacobian, decided from the structure of its spectrum.

One threshold alone decides a rank by luck: a redundancy that is exact at the
design (parallel joint axes) is only nearly exact at a perturbed iterate, where
its singular value may be 1e-6 or 1e-9 of the largest, above any fixed
``rcond``.  So the rank is decided by three rules, each documented and each
reported:

1. **rounding** -- singular values below ``max(rcond, ROUNDING)`` times the
   largest are zero;
2. **gap** -- a gap of at least ``GAP`` between consecutive singular values,
   with the smaller below ``WEAK`` times the largest, separates directions the
   data cannot see from those they can: the rank is cut there;
3. **structure** -- the rank at the nominal design, where the model's exact
   redundancies are exact, caps the rank at every iterate, over the
   directions that are weak there (relative singular values below
   ``STRUCTURE_WEAK``): a redundancy the design has by accident (a tool point
   on the flange's axis) that the data's machine plainly lacks is no structure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Relative singular values below this are rounding (a few hundred ulps).
ROUNDING = 1e3 * np.finfo(float).eps
#: A gap this large in the spectrum ...
GAP = 1e6
#: ... below this relative size separates numerically null directions.
WEAK = 1e-6
#: The rank at the design caps only directions weaker than this (relative) at the iterate.
STRUCTURE_WEAK = 1e-4


@dataclass(frozen=True)
class Rank:
    """A rank decision.

    Attributes
    ----------
    rank : int
    rule : str
        ``"full"``, ``"rcond"``, ``"gap"`` or ``"structure"``: what set it.
    text : str
        The decision in words, e.g. ``"gap of 7.6e+13 after 25 values"``.
    """

    rank: int
    rule: str
    text: str


def decide_rank(sigma, rcond: float, cap: int | None = None) -> Rank:
    """The rank of a matrix with singular values ``sigma`` (descending).

    Parameters
    ----------
    rcond : float
        The user's threshold, relative to the largest singular value.
    cap : int, optional
        The rank at the nominal design (rule 3).
    """
    sigma = np.asarray(sigma, dtype=float)
    n = sigma.size
    if n == 0 or not sigma[0] > 0:
        return Rank(0, "rcond", "no non-zero singular value")
    rel = sigma / sigma[0]
    floor = max(float(rcond), ROUNDING)
    rank = int(np.count_nonzero(rel > floor))
    rule, text = ("full", "full rank") if rank == n else \
        ("rcond", f"{n - rank} singular value(s) below {floor:.2g} of the largest")
    if rank > 1 and rel[rank - 1] < WEAK:
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = rel[:rank - 1] / rel[1:rank]
        hits = np.flatnonzero((rel[1:rank] < WEAK) & (ratios >= GAP))
        if hits.size:
            k = int(hits[0]) + 1
            text = (f"gap of {ratios[k - 1]:.2g} after {k} values (the next is {rel[k]:.2g} of the "
                    f"largest)")
            rank, rule = k, "gap"
    if cap is not None and cap < rank:
        capped = structure_cap(rel, rank, cap)
        if capped < rank:
            text = (f"the rank at the nominal design, {capped}, where the model's exact redundancies are "
                    f"exact (here the next values are {', '.join(f'{x:.2g}' for x in rel[capped:rank])} "
                    f"of the largest: near, not exact, redundancies)")
            rank, rule = int(capped), "structure"
    return Rank(rank, rule, text)


def structure_cap(rel, rank, cap):
    """The rank the design's ``cap`` leaves of ``rank``: the cap moves past the directions that are
    not weak at the iterate (relative singular values ``rel`` descending, at least ``STRUCTURE_WEAK``).

    Works on one spectrum ``(k,)`` with integers, or a batch ``(P, k)`` with arrays.
    """
    strong = np.count_nonzero(np.asarray(rel) >= STRUCTURE_WEAK, axis=-1)
    return np.minimum(rank, np.maximum(cap, strong))

"""Gauge freedoms of self-calibration, and the gauge-invariant quantities a mechanism names.

A machine measured by its own sensors alone does not see where its frames
are: moving the base joints of a hexapod rigidly, with every estimated pose
moved along, changes no sensor reading.  Such *gauge* motions are exact null
directions of the calibration.  A mechanism may name them
(``gauge_directions(d) -> {name: (p,) vector}``, infinitesimal motions in
the parameters' units) and name quantities they leave unchanged
(``invariants(d) -> {name: (value, kind)}``: distances between joints, leg
offsets).  Then

* the null space is reported as the gauge motions it contains, plus named
  combinations for whatever else the data do not determine;
* the default gauge is the minimum-norm one: every Gauss-Newton step has no
  component along the null directions, so the solution is the nominal design
  moved by the least change the data demand;
* standard errors are given for the invariants, ``gᵀ C g`` with ``g`` their
  gradient (central differences) and ``C`` the covariance of that gauge; a
  quantity whose gradient is not orthogonal to the null directions is not
  estimable and gets a note instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A gauge motion is a null direction when the part of it outside the null space is below this.
IN_NULL_SPACE = 1e-6
#: An invariant whose gradient along a null direction exceeds this (relative) is not estimable.
NOT_INVARIANT = 1e-5


@dataclass(frozen=True)
class Invariants:
    """Gauge-invariant quantities of a solution.

    Attributes
    ----------
    names, kinds, units : tuple of str
        Units: the mechanism's.
    values, std_error : ndarray
        In the mechanism's units; ``std_error`` NaN where ``notes`` says why.
    notes : tuple of str
    """

    names: tuple
    kinds: tuple
    units: tuple
    values: np.ndarray
    std_error: np.ndarray
    notes: tuple


def gauge_motions(mechanism, d):
    """``(names, G (p, g))`` of the mechanism's named gauge motions at ``d``, or None."""
    motions = mechanism.gauge_directions(np.asarray(d, float))
    if not motions:
        return None
    names = tuple(motions)
    return names, np.column_stack([np.asarray(motions[n], float) for n in names])


def split_null_space(N, G, names, scale):
    """Which gauge motions lie in the null space ``N (pf, k)``, and a basis of the rest.

    ``N`` and ``G (pf, g)`` are in the parameters' units; ``scale`` takes them to
    the solver's scaled coordinates, where "lies in" is decided.
    Returns ``(names in the null space, their vectors (pf, g'), rest (pf, k - rank of those))``.
    """
    Ns = N / scale[:, None]
    Qn = np.linalg.qr(Ns)[0]
    Gs = G / scale[:, None]
    norms = np.linalg.norm(Gs, axis=0)
    ok = norms > 0
    outside = np.linalg.norm(Gs - Qn @ (Qn.T @ Gs), axis=0) / np.where(ok, norms, 1.0)
    inside = ok & (outside < IN_NULL_SPACE)
    kept = [n for n, i in zip(names, inside) if i]
    Gin = Gs[:, inside]
    if Gin.shape[1] == 0:
        return (), G[:, :0], N
    U, sv, _ = np.linalg.svd(Gin, full_matrices=False)
    rank = int((sv > 1e-9 * sv[0]).sum())
    Qg = U[:, :rank]
    rest = Qn - Qg @ (Qg.T @ Qn)               # the null space less the gauge: k - rank directions
    u, s, _ = np.linalg.svd(rest, full_matrices=False)
    rest = u[:, : max(Qn.shape[1] - rank, 0)] * scale[:, None]
    return tuple(kept), G[:, inside], rest


def invariants(mechanism, d, covariance, null_directions, step=1e-6) -> Invariants | None:
    """The mechanism's invariants at ``d`` with standard errors from ``covariance (p, p)``.

    ``null_directions (p, k)`` (parameter units): an invariant must not move along them.
    """
    d = np.asarray(d, float)
    base = mechanism.invariants(d)
    if not base:
        return None
    names = tuple(base)
    values = np.array([float(base[n][0]) for n in names])
    kinds = tuple(str(base[n][1]) for n in names)
    grad = np.empty((len(names), d.size))
    for j in range(d.size):
        h = step * max(1.0, abs(d[j]))
        up, down = d.copy(), d.copy()
        up[j] += h
        down[j] -= h
        fu, fd = mechanism.invariants(up), mechanism.invariants(down)
        grad[:, j] = [(float(fu[n][0]) - float(fd[n][0])) / (2 * h) for n in names]
    var = np.einsum("ip,pq,iq->i", grad, covariance, grad)
    se = np.sqrt(np.maximum(var, 0.0))
    notes = [""] * len(names)
    if null_directions is not None and null_directions.shape[1]:
        Nn = null_directions / np.linalg.norm(null_directions, axis=0)
        along = np.abs(grad @ Nn).max(axis=1) / np.maximum(np.linalg.norm(grad, axis=1), 1e-300)
        for i in np.flatnonzero(along > NOT_INVARIANT):
            se[i] = np.nan
            notes[i] = "not estimable: changes along a null direction of these data"
    return Invariants(names, kinds, tuple(mechanism.units_of(kinds)), values, se, tuple(notes))

"""Commanding a calibrated machine: the calibrated region, the predicted error at a target.

Pure numerics (numpy, scipy) behind :meth:`mechcal.results.LoadedResults.command`
and ``mechcal command`` (docs/commands.md):

* :class:`Region`: where the model was calibrated, the convex hull of the
  calibration poses' positional outputs (``scipy.spatial.ConvexHull``, its
  facets as half-spaces, for two or three of them; one is an interval; a flat
  or degenerate set of poses, or more than three positional outputs, fall
  back to their bounding box), grown by a small margin;
* :func:`predicted_error`: the standard deviation of the position the
  calibrated model commands, from the parameters' covariance propagated to
  each target.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

#: A target within this fraction of the region's largest extent from it counts as inside: the
#: calibration poses are measured with noise, and a pin plate's corners are targets on its boundary.
MARGIN = 1e-3
#: The hull is used for at most this many coordinates (its facets grow steeply in number beyond).
MAX_HULL_DIMENSIONS = 3


def commanded_columns(names, derived=()) -> list[int]:
    """The outputs a target gives: all but a mechanism's ``derived_outputs`` (readings, not commanded)."""
    derived = set(derived)
    return [j for j, n in enumerate(names) if n not in derived]


def positional_columns(names, kinds, derived=()) -> list[int]:
    """The commanded outputs of length kind (all commanded ones where none is a length): the
    coordinates of the calibrated region, the predicted error and a compensation table."""
    cols = commanded_columns(names, derived)
    return [j for j in cols if kinds[j] == "length"] or cols


@dataclass(frozen=True)
class Region:
    """The region of the calibration poses in some output coordinates, grown by :data:`MARGIN`.

    Attributes
    ----------
    columns : tuple of int
        Which output columns it covers.
    method : str
        ``convex hull`` or ``bounding box``.
    why : str
        Why the box stands for the hull (empty for the hull).
    lower, upper : ndarray (k,)
        The bounding box of the poses.
    margin : float
        How far outside (in the outputs' unit) a target still counts as inside.
    facets : ndarray (F, k + 1) or None
        The hull's facets ``n·x + c <= 0`` with unit outward normals ``n``.
    """

    columns: tuple
    method: str
    why: str
    lower: np.ndarray
    upper: np.ndarray
    margin: float
    facets: np.ndarray | None = None

    @classmethod
    def of(cls, points, columns) -> "Region":
        """The region of ``points (n, q)`` in ``columns`` (finite rows only)."""
        X = np.asarray(points, float)[:, list(columns)]
        X = X[np.isfinite(X).all(axis=1)]
        if X.shape[0] == 0:
            raise ValueError("no calibration pose with finite outputs")
        lower, upper = X.min(axis=0), X.max(axis=0)
        margin = MARGIN * float((upper - lower).max())
        k = X.shape[1]
        box = functools.partial(cls, tuple(columns), "bounding box", lower=lower, upper=upper,
                                margin=margin)
        if k > MAX_HULL_DIMENSIONS:
            return box(why=f"{k} positional outputs (the hull is used for at most {MAX_HULL_DIMENSIONS})")
        if k == 1:
            return box(why="")           # an interval is its own hull
        from scipy.spatial import ConvexHull, QhullError

        try:
            hull = ConvexHull(X)
        except (QhullError, ValueError):
            return box(why=f"the calibration poses span fewer than {k} dimensions (no hull)")
        return cls(tuple(columns), "convex hull", "", lower, upper, margin, hull.equations)

    def inside(self, targets) -> np.ndarray:
        """Boolean mask ``(n,)``: the targets ``(n, q)`` inside the region (within the margin)."""
        T = np.asarray(targets, float)[:, list(self.columns)]
        if self.facets is not None:
            ok = np.ones(len(T), bool)
            for facet in self.facets:      # a few passes over the targets each (no (n, F) matrix)
                ok &= T @ facet[:-1] + facet[-1] <= self.margin
            return ok
        return ((T >= self.lower - self.margin) & (T <= self.upper + self.margin)).all(axis=1)


def sensitivities(jd, jv) -> np.ndarray:
    """``G = -(∂f/∂v)⁻¹ ∂f/∂d`` per pose ``(n, q, p)``: how the modelled outputs move with ``d``.

    ``jd (n, m, p)``, ``jv (n, m, q)``; a non-square ``∂f/∂v`` (more constraints
    than outputs) takes its pseudo-inverse.
    """
    n, m, q = jv.shape
    if m == q:
        if np.array_equal(jv, np.broadcast_to(np.eye(q), jv.shape)):
            return -jd                      # explicit: f = v - g(d, s)
        return -np.linalg.solve(jv, jd)
    return -np.linalg.pinv(jv) @ jd


def predicted_error(jd, jv, covariance, use, rows) -> np.ndarray:
    """Standard deviation ``(n,)`` of the position the calibrated model commands, at each target.

    At fixed inputs the true machine's outputs differ from the model's by
    ``G δd`` to first order; with ``δd`` of covariance ``C`` the position error
    has covariance ``G C Gᵀ``, and its radial standard deviation over the
    output ``rows`` is ``sqrt(trace)``: the same quantity as the results'
    ``predicted_positioning_rms``, per target.

    Parameters
    ----------
    jd, jv : ndarray (n, m, p), (n, m, q)
        ``∂f/∂d`` and ``∂f/∂v`` at the commands and targets.
    covariance : ndarray (p, p)
        Of the identified parameters.
    use : ndarray of bool (p,)
        The parameters whose covariance is known (calibrated, identifiable).
    rows : sequence of int
        The outputs the error is measured in (the positional ones).
    """
    use = np.asarray(use, bool)
    if not use.any() or not len(rows):
        return np.zeros(jd.shape[0])
    G = sensitivities(jd[:, :, use], jv)[:, list(rows)]
    C = np.asarray(covariance, float)[np.ix_(use, use)]
    variance = ((G @ C) * G).sum(axis=(1, 2))
    return np.sqrt(np.maximum(variance, 0.0))

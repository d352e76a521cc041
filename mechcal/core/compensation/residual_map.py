"""The residual map: a smooth vector field of the calibrated model's remaining error.

The field is a thin-plate smoothing spline (``scipy.interpolate.RBFInterpolator``,
kernel ``thin_plate_spline``, degree 1, a ``smoothing`` parameter) through the
residual displacements of the calibration poses, in one of two spaces:

``outputs``
    argument: the measured outputs (the commanded ones); value: the output
    displacement ``e`` from the model's outputs to the true ones (measured
    minus computed).  The machine is at ``v`` where the model with the
    commanded inputs says ``v - e(v)``: to reach a target ``t``, command the
    model to ``t - e(t)``.
``inputs``
    argument: the encoder readings ``s``; value: the input correction ``e``
    with which the model reaches the measured outputs, ``f(d, s + e, v) = 0``.
    The machine at readings ``s`` is where the model is at ``s + e(s)``: to
    reach a target, solve ``s + e(s) = s_model`` for the readings ``s``.

The coordinates are scaled to the box of the calibration poses with one scale
per kind (lengths by the largest extent of the length coordinates, angles
likewise), so that a smoothing value means the same on a 1 m machine as on a
10 m one and the spline stays rotation-invariant within a kind.  The map is
defined by its centres (scaled), its values there, the smoothing and the
neighbours: ``RBFInterpolator`` of those reproduces it exactly, which is what
is stored in results.nc.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...errors import DomainError, UserError, describe_rows

KERNEL = "thin_plate_spline"
DEGREE = 1
#: At most this many centres in one global spline (its solve is O(n^3)); more need ``neighbors``.
MAX_CENTRES = 2000
#: ``smoothing: auto`` chooses among these (scaled coordinates): from nearly interpolating to nearly affine.
SMOOTHING_GRID = tuple(float(10.0 ** e) for e in np.arange(-5.0, 2.01, 0.5))
#: Targets may lie this far outside the box of the calibration poses (scaled units) before
#: :func:`apply` calls it extrapolation.
BOX_MARGIN = 0.02
SPACES = ("outputs", "inputs")


@dataclass(frozen=True)
class Scaling:
    """``x_scaled = (x - offset) / scale``: the box of the calibration poses, one scale per kind."""

    offset: np.ndarray
    scale: np.ndarray

    @classmethod
    def of(cls, X, kinds) -> "Scaling":
        X = np.asarray(X, float)
        lo, hi = X.min(axis=0), X.max(axis=0)
        kinds = np.asarray(kinds)
        scale = np.ones(X.shape[1])
        for kind in set(kinds.tolist()):
            cols = kinds == kind
            extent = float((hi - lo)[cols].max())
            scale[cols] = extent if extent > 0 else 1.0
        return cls(lo, scale)

    def __call__(self, X):
        return (np.asarray(X, float) - self.offset) / self.scale


@dataclass(frozen=True, eq=False)
class ResidualMap:
    """A fitted residual map (see the module docstring).

    Attributes
    ----------
    space : str
        ``outputs`` or ``inputs``.
    names : tuple of str
        The map's coordinates (the outputs or inputs it takes and corrects).
    offset, scale : ndarray (k,)
        The scaling of the coordinates (mechanism units).
    centres : ndarray (n, k)
        The calibration poses, scaled.
    values : ndarray (n, k)
        The residual displacements there (mechanism units).
    smoothing : float
    neighbors : int or None
        Local splines of this many nearest centres (None: one global spline).
    """

    space: str
    names: tuple
    offset: np.ndarray
    scale: np.ndarray
    centres: np.ndarray
    values: np.ndarray
    smoothing: float
    neighbors: int | None = None
    _spline: object = field(default=None, repr=False, compare=False)

    @property
    def scaling(self) -> Scaling:
        return Scaling(self.offset, self.scale)

    def spline(self):
        """The ``RBFInterpolator`` that is the map (built once)."""
        if self._spline is None:
            object.__setattr__(self, "_spline", _interpolator(self.centres, self.values, self.smoothing,
                                                              self.neighbors))
        return self._spline

    def field(self, X) -> np.ndarray:
        """The map's value ``e(x)`` ``(n, k)`` at coordinates ``X`` (mechanism units)."""
        X = np.asarray(X, float)
        if len(X) == 0:
            return np.zeros((0, len(self.names)))
        return self.spline()(self.scaling(X))

    def outside(self, X) -> np.ndarray:
        """Mask ``(n,)`` of the rows of ``X`` outside the box of the centres (beyond :data:`BOX_MARGIN`)."""
        Z = self.scaling(X)
        lo, hi = self.centres.min(axis=0), self.centres.max(axis=0)
        return ((Z < lo - BOX_MARGIN) | (Z > hi + BOX_MARGIN)).any(axis=1)


def _interpolator(centres, values, smoothing, neighbors):
    from scipy.interpolate import RBFInterpolator

    return RBFInterpolator(centres, values, neighbors=neighbors, smoothing=smoothing, kernel=KERNEL,
                           degree=DEGREE)


def fit_map(space: str, names, X, U, smoothing: float, neighbors=None, scaling=None,
            kinds=None) -> ResidualMap:
    """The residual map through displacements ``U (n, k)`` at coordinates ``X (n, k)``.

    ``scaling`` defaults to the box of ``X`` (one scale per entry of ``kinds``).
    """
    X, U = np.asarray(X, float), np.asarray(U, float)
    check_size(len(X), len(names), neighbors)
    scaling = scaling or Scaling.of(X, kinds if kinds is not None else ["length"] * X.shape[1])
    return ResidualMap(space, tuple(names), scaling.offset, scaling.scale, scaling(X), U, float(smoothing),
                       neighbors)


def minimum_centres(k: int, neighbors=None) -> int:
    """The fewest centres a degree-1 spline in ``k`` coordinates can be fitted to: more than its
    ``k + 1`` polynomial terms (and at least ``neighbors``)."""
    return max(k + 2, neighbors or 0)


def check_size(n: int, k: int, neighbors=None) -> None:
    """Refuse maps that cannot be fitted or that would cost too much (key ``residual_map``)."""
    if n < minimum_centres(k, neighbors):
        raise UserError(f"a residual map in {k} coordinates needs at least {minimum_centres(k, neighbors)} "
                        f"poses, got {n}", key="residual_map")
    if neighbors is None and n > MAX_CENTRES:
        raise UserError(f"{n} poses are more than one spline of {MAX_CENTRES} (its solve is O(n^3)); "
                        f"set 'neighbors' (e.g. 100) for local splines", key="residual_map.neighbors")


def cv_fields(folds, smoothings, neighbors, kinds):
    """For each smoothing, the maps of every fold evaluated at the fold's held-out poses.

    ``folds`` is a sequence of ``(X_train, U_train, X_test)``; returns a list
    (one per fold) of arrays ``(len(smoothings), n_test, k)``.  The scaling of
    each fold is its own training poses' box (nothing of the held-out poses
    enters the fit).
    """
    out = []
    for X_train, U_train, X_test in folds:
        scaling = Scaling.of(X_train, kinds)
        Z, Zt = scaling(X_train), scaling(X_test)
        out.append(np.stack([_interpolator(Z, U_train, s, neighbors)(Zt) for s in smoothings]))
    return out


def apply(residual_map: ResidualMap, X, *, extrapolate: bool = False, tol: float = 1e-12,
          max_iter: int = 50) -> np.ndarray:
    """The corrected coordinates for ``X`` (a pure function of the map and ``X``).

    ``outputs``: ``X`` are targets; returns ``X - e(X)``, the targets to
    command the calibrated model to.  ``inputs``: ``X`` are the calibrated
    model's inputs for the targets; returns the readings ``s`` with
    ``s + e(s) = X`` (fixed-point iteration: the map's slope is tiny).

    Raises
    ------
    DomainError
        Rows of ``X`` outside the box of the calibration poses (a spline
        extrapolates badly), unless ``extrapolate``.
    """
    X = np.asarray(X, float)
    if X.ndim != 2 or X.shape[1] != len(residual_map.names):
        raise ValueError(f"expected shape (n, {len(residual_map.names)}), got {X.shape}")
    if not extrapolate:
        bad = residual_map.outside(X)
        if bad.any():
            rows = np.flatnonzero(bad)
            raise DomainError(f"{len(rows)} point(s) outside the box of the calibration poses that the "
                              f"residual map was fitted on: rows {describe_rows(rows)}", rows)
    if residual_map.space == "outputs":
        return X - residual_map.field(X)
    S = X.copy()
    for _ in range(max_iter):
        new = X - residual_map.field(S)
        done = np.abs(new - S).max(initial=0.0) <= tol * (1.0 + np.abs(X).max(initial=0.0))
        S = new
        if done:
            return S
    raise DomainError(f"the input correction did not converge in {max_iter} iterations")

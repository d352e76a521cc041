"""Cross-validation: folds, per-pose losses and the rules that choose by them.

Every choice of the compensation (the map's smoothing, the extended model's
order, the method) is made on k-fold cross-validation of the calibration data
alone: each fold's poses are predicted by a calibration (and a map) fitted to
the other folds.  The validation data never enter.  The poses that span the
box of the data (:func:`boundary_poses`) stay in every training set, so that
every held-out pose lies inside the range its predictors were fitted on.

The loss of a pose is the squared output error ``u`` after compensation,
weighted by the outputs' standard deviations: ``sum_q (u_q / sigma_q)^2``.
Choices compare the mean loss over the poses; since the candidates are
evaluated on the same poses, their difference has a *paired* standard error,
which both rules below use:

* :func:`one_se`: among candidates ordered from the simplest, the simplest
  whose mean loss is within one standard error of the best (the one-standard-
  error rule of Breiman et al.);
* :func:`gain`: a compensation replaces the plain model only if it lowers the
  mean loss by more than ``margin`` standard errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def boundary_poses(X) -> np.ndarray:
    """Mask ``(n,)`` of the poses with the least or greatest value of some column of ``X``.

    They span the box of the poses: held out, they would ask every method to
    extrapolate (a polynomial or a spline beyond its data), which no method
    is meant to do in use, inside the calibrated region.
    """
    X = np.asarray(X, float)
    keep = np.zeros(len(X), bool)
    if len(X):
        keep[np.argmin(X, axis=0)] = True
        keep[np.argmax(X, axis=0)] = True
    return keep


def spanning_poses(mechanism, data) -> np.ndarray:
    """The poses never held out: the least and greatest of each input and commanded output."""
    derived = set(mechanism.derived_outputs)
    cols = [j for j, n in enumerate(mechanism.output_names) if n not in derived]
    V = data.V[:, cols]
    # A lost marker (an empty cell) spans nothing: its columns do not decide.
    finite = np.isfinite(V).all(axis=0)
    return boundary_poses(np.column_stack([data.S, V[:, finite]]))


def fold_labels(n: int, folds: int, seed: int, keep=None) -> np.ndarray:
    """Fold index ``(n,)`` of every pose: a seeded permutation dealt round-robin (sizes differ by <= 1).

    Poses in the mask ``keep`` get ``-1``: they are in every training set and never held out.
    """
    keep = np.zeros(n, bool) if keep is None else np.asarray(keep, bool)
    labels = np.full(n, -1)
    held = np.flatnonzero(~keep)
    labels[held[np.random.default_rng(seed).permutation(held.size)]] = np.arange(held.size) % folds
    return labels


def output_error(mechanism, d, S, V) -> np.ndarray:
    """``u (n, q)``: the output displacement that closes the constraints, ``J_v u = f``.

    For an explicit mechanism ``u = f``, measured minus computed outputs.
    """
    f, _, _, Jv = mechanism.evaluate(np.asarray(d, float), np.asarray(S, float), np.asarray(V, float))
    if mechanism.explicit:
        return f
    return np.einsum("nqm,nm->nq", np.linalg.pinv(Jv), f)


def input_correction(mechanism, d, S, V) -> np.ndarray:
    """``e (n, r)``: the input change that closes the constraints, ``f + J_s e = 0`` (least squares)."""
    f, _, Js, _ = mechanism.evaluate(np.asarray(d, float), np.asarray(S, float), np.asarray(V, float))
    return -np.einsum("nrm,nm->nr", np.linalg.pinv(Js), f)


@dataclass(frozen=True)
class Score:
    """Errors of one candidate on a set of poses.

    Attributes
    ----------
    loss : ndarray (n,)
        Per pose, ``sum_q (u_q / sigma_q)^2``.
    rms, max : float
        RMS and largest absolute output error over the length outputs
        (mechanism units).
    """

    loss: np.ndarray
    rms: float
    max: float

    @property
    def mean(self) -> float:
        return float(self.loss.mean())


def score(U, weights, length) -> Score:
    """The :class:`Score` of output errors ``U (n, q)``; ``weights`` ``1/sigma`` per output,
    ``length`` a mask of the length outputs."""
    U = np.asarray(U, float)
    L = U[:, np.asarray(length, bool)]
    rms = float(np.sqrt(np.mean(L**2))) if L.size else float("nan")
    return Score(((U * weights) ** 2).sum(axis=1), rms, float(np.abs(L).max(initial=0.0)))


def paired(a: Score, b: Score) -> tuple[float, float]:
    """Mean and standard error of ``a.loss - b.loss`` over the poses."""
    diff = a.loss - b.loss
    se = float(diff.std(ddof=1) / np.sqrt(diff.size)) if diff.size > 1 else float("inf")
    return float(diff.mean()), se


def one_se(scores) -> int:
    """Index of the simplest score (``scores`` ordered from the simplest) within one paired
    standard error of the best."""
    best = int(np.argmin([s.mean for s in scores]))
    for k, s in enumerate(scores[:best + 1]):
        mean, se = paired(s, scores[best])
        if mean <= se:
            return k
    return best


def gain(base: Score, candidate: Score, margin: float) -> tuple[bool, float, float]:
    """Whether ``candidate`` lowers the mean loss below ``base``'s by more than ``margin`` standard
    errors; with the gain and its standard error."""
    mean, se = paired(base, candidate)
    return bool(mean > margin * se), mean, se


def bic(rss: float, n_equations: int, rank: int) -> float:
    """Schwarz's criterion ``N log(RSS / N) + k log N`` (Gaussian errors of unknown variance)."""
    return float(n_equations * np.log(rss / n_equations) + rank * np.log(n_equations))

"""Calibrations that do not overfit: how many parameters the data support, chosen on held-out poses.

Thirty free parameters fitted to 27 poses explain the calibration data and
predict new poses worse than a fit of the frames alone.  Two tools:

* :func:`cross_validate`: the candidates are the prefixes of the identifiable
  set in its pivoted-QR order (the best determined first), with the declared
  frame parameters first; each is fitted on k-1 folds of the calibration data
  and scored on the held-out fold: the mean whitened squared residual of the
  held-out poses.  The least wins.  The folds are the compensation stage's
  (:func:`~mechcal.core.compensation.cross_validation.fold_labels`: the poses
  that span the data's box stay in every training set).
* :func:`frames_only`: with validation data and declared frames, the
  calibrated model's whitened validation RMS beside that of a fit of the
  frames alone on the same calibration data: worse is a warning.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from ..errors import UserError
from .compensation.cross_validation import fold_labels, spanning_poses
from .problem import make_problem
from .solver import gauss_newton

#: Folds of the selection's cross-validation: bounds on what a setting can ask for.
MIN_FOLDS, MAX_FOLDS = 2, 50


@dataclass(frozen=True)
class CrossValidation:
    """The cross-validation curve of the candidate free sets.

    Attributes
    ----------
    n_free : ndarray of int (K,)
        The candidates' sizes (prefixes of ``order``).
    error, error_se : ndarray (K,)
        Mean whitened squared residual of the held-out poses and its standard
        error over the poses (inf: a fold could not be fitted).
    order : tuple of str
        The identifiable parameters, frames first, then in pivoted-QR order.
    selected : int
        The chosen size (the least ``error``).
    folds, seed : int
    """

    n_free: np.ndarray
    error: np.ndarray
    error_se: np.ndarray
    order: tuple
    selected: int
    folds: int
    seed: int

    @property
    def selected_names(self) -> tuple:
        return self.order[:self.selected]


@dataclass(frozen=True)
class FramesOnly:
    """The calibrated model against a fit of the frames alone, on the validation poses (whitened RMS)."""

    calibrated: float
    frames_only: float
    n_frames: int

    @property
    def worse(self) -> bool:
        return self.calibrated > self.frames_only


def candidate_order(mechanism, identifiability) -> tuple:
    """The kept parameters, the declared frame parameters first, each group in pivoted-QR order."""
    names = mechanism.parameter_names
    kept = identifiability.kept
    pivots = [int(j) for j in identifiability.pivots if kept[int(j)]]
    pivots += [j for j in np.flatnonzero(kept) if j not in set(pivots)]
    frames = set(mechanism.frames.parameter_names) if mechanism.frames is not None else set()
    first = [names[j] for j in pivots if names[j] in frames]
    return tuple(first + [names[j] for j in pivots if names[j] not in frames])


def _fit(mechanism, data, names, sigma, d0, options, prior=None):
    """The least-squares solution for the free ``names`` from ``d0``, or None where it cannot be had."""
    mask = np.isin(mechanism.parameter_names, names)
    try:
        problem = make_problem(mechanism, data, mask, sigma, options.chunk_size, prior=prior)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            history, status, _ = gauss_newton(problem, d0, options)
    except UserError:
        return None
    return history[-1].d


def held_out_loss(mechanism, data, d, sigma) -> np.ndarray | None:
    """Per pose the mean whitened squared residual at ``d`` (``(n,)``), or None outside the domain."""
    try:
        problem = make_problem(mechanism, data, np.ones(len(d), bool), sigma, count=False)
        white, _ = problem.whitened(d)
    except UserError:
        return None
    with np.errstate(invalid="ignore"):
        return np.nanmean(white * white, axis=1)


def cross_validate(mechanism, data, order, n_min, d0, sigma, options, folds=5, seed=0) -> CrossValidation:
    """Score every prefix of ``order`` from ``n_min`` parameters on by ``folds``-fold cross-validation.

    ``sigma`` in the data's units (as stated); the fits start at ``d0`` (the
    full calibration's start) and use ``options`` (least squares).
    """
    n = data.n
    if not MIN_FOLDS <= folds <= min(MAX_FOLDS, n):
        raise UserError(f"folds: from {MIN_FOLDS} to {min(MAX_FOLDS, n)} (the number of poses), "
                        f"got {folds}", key="parameters.folds")
    labels = fold_labels(n, folds, seed, spanning_poses(mechanism, data))
    options = replace(options, loss="linear")
    sizes = np.arange(max(n_min, 1), len(order) + 1)
    error, se = np.full(sizes.size, np.inf), np.full(sizes.size, np.inf)
    held = labels >= 0
    for i, k in enumerate(sizes):
        loss = np.full(n, np.nan)
        for fold in range(folds):
            train, test = np.flatnonzero(labels != fold), np.flatnonzero(labels == fold)
            d = _fit(mechanism, data.subset(train), order[:k], sigma, d0, options)
            out = None if d is None else held_out_loss(mechanism, data.subset(test), d, sigma)
            if out is None:
                break
            loss[test] = out
        else:
            values = loss[held]
            error[i] = float(values.mean())
            se[i] = float(values.std(ddof=1) / np.sqrt(values.size)) if values.size > 1 else np.inf
    if not np.isfinite(error).any():
        raise UserError("no candidate free set could be fitted on every fold (too few poses for the "
                        "folds?)", key="parameters.select")
    selected = int(sizes[int(np.argmin(error))])
    return CrossValidation(sizes, error, se, tuple(order), selected, int(folds), int(seed))


def frames_only(mechanism, data, validation, result, sigma, options, prior=None) -> FramesOnly | None:
    """The calibrated model's and a frames-only fit's whitened RMS on ``validation`` (None: no comparison)."""
    if mechanism.frames is None or validation is None or validation.self_calibration:
        return None
    frame_names = [n for n, f in zip(mechanism.parameter_names, result.free)
                   if f and n in set(mechanism.frames.parameter_names)]
    if not frame_names or len(frame_names) == int(result.free.sum()):
        return None
    d = _fit(mechanism, data, frame_names, sigma, result.d_start, replace(options, loss="linear"), prior)
    if d is None:
        return None
    a = held_out_loss(mechanism, validation, result.d, sigma)
    b = held_out_loss(mechanism, validation, d, sigma)
    if a is None or b is None:
        return None
    return FramesOnly(float(np.sqrt(np.nanmean(a))), float(np.sqrt(np.nanmean(b))), len(frame_names))


__all__ = ["CrossValidation", "FramesOnly", "candidate_order", "cross_validate", "frames_only",
           "held_out_loss", "MIN_FOLDS", "MAX_FOLDS"]

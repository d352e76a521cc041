"""The methods, cross-validated on the calibration data: plain model, residual map, extended model.

Each fold's poses are predicted by fits to the other folds only: the plain
calibration (Gauss-Newton with the pipeline's settings and free parameters),
the residual map through that calibration's residuals, the extended model
identified like the plain one.  The errors are output errors after
compensation (:func:`mechcal.core.compensation.cross_validation.output_error`),
scored per pose.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ...core.calibrate import solve
from ...core.compensation.cross_validation import (
    Score,
    fold_labels,
    input_correction,
    output_error,
    score,
    spanning_poses,
)
from ...core.compensation.extended import ExtendedMechanism, build_terms
from ...core.compensation.residual_map import cv_fields, fit_map
from ...core.solver import SolverOptions


@dataclass(frozen=True, eq=False)
class Setup:
    """What every fit of one compensation run shares.

    ``weights`` are ``1/sigma`` per output (mechanism units; 1 without
    sigma), ``length`` marks the length outputs, ``commanded`` the outputs a
    target gives (not a mechanism's ``derived_outputs``).
    """

    mechanism: object
    data: object
    d: np.ndarray
    free: np.ndarray
    sigma: dict | None
    options: SolverOptions
    labels: np.ndarray
    weights: np.ndarray
    length: np.ndarray
    commanded: np.ndarray
    d_start: np.ndarray | None = None

    @classmethod
    def of(cls, mechanism, data, result, sigma, options, folds: int, seed: int) -> "Setup":
        from ...core.parameters import sigma_in_mechanism_units

        s = sigma_in_mechanism_units(mechanism, sigma, data) or {}
        weights = np.array([1.0 / s[n] if s.get(n) else 1.0 for n in mechanism.output_names])
        derived = set(mechanism.derived_outputs)
        commanded = np.array([j for j, n in enumerate(mechanism.output_names) if n not in derived])
        labels = fold_labels(data.n, folds, seed, spanning_poses(mechanism, data))
        return cls(mechanism, data, np.asarray(result.d, float), np.asarray(result.free, bool), sigma,
                   options, labels, weights, np.array([k == "length" for k in mechanism.output_kinds]),
                   commanded, np.asarray(result.d_start, float))

    @property
    def n_folds(self) -> int:
        return int(self.labels.max()) + 1

    def folds(self):
        """``(train, test)`` pose indices of every fold."""
        for k in range(self.n_folds):
            yield np.flatnonzero(self.labels != k), np.flatnonzero(self.labels == k)

    @property
    def held(self) -> np.ndarray:
        """Mask of the poses some fold holds out (the others are in every training set)."""
        return self.labels >= 0

    def score(self, U) -> Score:
        """The score of output errors ``U`` (every row)."""
        return score(U, self.weights, self.length)

    def cv_score(self, U) -> Score:
        """The score of held-out output errors ``U`` of all poses, over the poses held out."""
        return score(np.asarray(U)[self.held], self.weights, self.length)

    def fit(self, mechanism, data, free, d0=None):
        """The calibration of ``data`` (warnings silenced: a fold's fit is one of many), from ``d0``
        or where the full calibration started (an extended model: its own design)."""
        if d0 is None and self.d_start is not None and mechanism is self.mechanism:
            d0 = self.d_start
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return solve(mechanism, data, free=free, sigma=self.sigma, d0=d0, options=self.options)


# ----------------------------------------------------------------------------- plain model
def cv_plain(setup: Setup):
    """The plain model's held-out output errors (its :class:`Score`) and each fold's solution."""
    U = np.full(setup.data.V.shape, np.nan)
    fold_d = []
    for train, test in setup.folds():
        d = setup.fit(setup.mechanism, setup.data.subset(train), setup.free).d
        fold_d.append(d)
        U[test] = output_error(setup.mechanism, d, setup.data.S[test], setup.data.V[test])
    return setup.cv_score(U), fold_d


# ----------------------------------------------------------------------------- residual map
def map_names(setup: Setup, space: str) -> tuple:
    m = setup.mechanism
    if space == "inputs":
        return tuple(m.input_names)
    return tuple(m.output_names[j] for j in setup.commanded)


def map_kinds(setup: Setup, space: str) -> list:
    m = setup.mechanism
    return list(m.input_kinds) if space == "inputs" else [m.output_kinds[j] for j in setup.commanded]


def map_samples(setup: Setup, d, S, V, space: str):
    """The map's coordinates and the residual displacements there, at parameters ``d``."""
    if space == "inputs":
        return S, input_correction(setup.mechanism, d, S, V)
    cols = setup.commanded
    return V[:, cols], output_error(setup.mechanism, d, S, V)[:, cols]


def errors_after_map(setup: Setup, d, S, V, fields, space: str):
    """Output errors ``(L, n, q)`` after each of ``L`` map fields ``(L, n, k)`` corrects the poses."""
    L, n = fields.shape[:2]
    S_all, V_all = np.tile(S, (L, 1)), np.tile(V, (L, 1))
    flat = fields.reshape(L * n, -1)
    if space == "inputs":
        S_all = S_all + flat
    else:
        V_all[:, setup.commanded] -= flat
    return output_error(setup.mechanism, d, S_all, V_all).reshape(L, n, -1)


def cv_map(setup: Setup, fold_d, space: str, smoothings, neighbors) -> list:
    """Held-out :class:`Score` of the residual map at each smoothing (maps fitted per fold)."""
    S, V = setup.data.S, setup.data.V
    parts, tests = [], []
    for (train, test), d in zip(setup.folds(), fold_d):
        X_train, U_train = map_samples(setup, d, S[train], V[train], space)
        X_test = S[test] if space == "inputs" else V[test][:, setup.commanded]
        parts.append((X_train, U_train, X_test))
        tests.append((test, d))
    fields = cv_fields(parts, smoothings, neighbors, map_kinds(setup, space))
    U = np.full((len(smoothings),) + V.shape, np.nan)
    for (test, d), field in zip(tests, fields):
        U[:, test] = errors_after_map(setup, d, S[test], V[test], field, space)
    return [setup.cv_score(u) for u in U]


def full_map(setup: Setup, space: str, smoothing: float, neighbors):
    """The residual map of the whole calibration data at the plain solution."""
    X, U = map_samples(setup, setup.d, setup.data.S, setup.data.V, space)
    return fit_map(space, map_names(setup, space), X, U, smoothing, neighbors, kinds=map_kinds(setup, space))


def map_errors(setup: Setup, residual_map, data):
    """Output errors ``(n, q)`` of ``data`` after the map corrects them (the plain solution)."""
    X = data.S if residual_map.space == "inputs" else data.V[:, setup.commanded]
    field = residual_map.field(X)[None]
    return errors_after_map(setup, setup.d, data.S, data.V, field, residual_map.space)[0]


# ----------------------------------------------------------------------------- extended model
def travel(setup: Setup) -> dict:
    """Each input's range over the calibration poses (the polynomials' domain)."""
    S = setup.data.S
    return {n: (float(S[:, j].min()), float(S[:, j].max()))
            for j, n in enumerate(setup.mechanism.input_names)}


def extended_mechanisms(setup: Setup, declared, orders, drive_pitch) -> list:
    """One :class:`ExtendedMechanism` per order (``drive_pitch`` in mechanism units, or None)."""
    span = travel(setup)
    return [ExtendedMechanism(declared.model, setup.mechanism, build_terms(declared, o, drive_pitch, span))
            for o in orders]


def extended_free(setup: Setup, ext) -> np.ndarray:
    return np.r_[setup.free, np.ones(len(ext.parameter_names) - len(setup.free), bool)]


def cv_extended(setup: Setup, mechanisms) -> list:
    """Held-out :class:`Score` of each extended mechanism (identified per fold)."""
    out = []
    S, V = setup.data.S, setup.data.V
    for ext in mechanisms:
        U = np.full(V.shape, np.nan)
        free = extended_free(setup, ext)
        for train, test in setup.folds():
            d = setup.fit(ext, setup.data.subset(train), free).d
            U[test] = output_error(ext, d, S[test], V[test])
        out.append(setup.cv_score(U))
    return out


def fit_extended(setup: Setup, ext):
    """The extended model identified on the whole calibration data."""
    return setup.fit(ext, setup.data, extended_free(setup, ext))

"""Observability indices of a pose set, and the positioning uncertainty it predicts.

Before anything is measured, the poses of a calibration can be judged by the
whitened Jacobian ``J`` of the free parameters at the nominal design: the
Jacobian the calibration itself will linearise, built by
:class:`~mechcal.core.problem.CalibrationProblem` (weights from ``sigma``,
implicit constraints whitened per pose, unmeasured outputs eliminated by
variable projection), so that ``(JᵀJ)⁻¹`` is the covariance of the estimate
for the stated noise.  With ``σ_1 ≥ ... ≥ σ_p`` its singular values:

==========  ======================================  =========================
index       definition                              better
==========  ======================================  =========================
``C``       ``cond(JᵀJ) = (σ_1 / σ_p)²``            smaller
``O1``      ``(σ_1 σ_2 ... σ_p)^(1/p)``             larger (D-optimality)
``O2``      ``σ_p / σ_1``                           larger
``O3``      ``σ_p``                                 larger
``O4``      ``σ_p² / σ_1`` (noise amplification)    larger
``O5``      ``1 / Σ_k (1 / σ_k)``                   larger
==========  ======================================  =========================

Each is given in the parameters' own units (mixed mm and rad: numbers that
change with the units) and with the columns of ``J`` scaled (unit-free).  The
column scaling ``D`` (scaled parameter = parameter / D) is by default that of
the pose set itself (unit-norm columns, as the solver scales); to compare
subsets of one candidate set pass the candidates' scale
(:func:`candidate_scale`), so that every subset is measured with the same
yardstick.  A rank-deficient set (the rank decided as the solver does,
:func:`mechcal.core.rank.decide_rank`) has ``C = inf`` and ``O1 ... O5 = 0``.

The predicted positioning uncertainty over task poses is ``G_t C_d G_tᵀ`` with
``C_d = (JᵀJ)⁻¹`` and ``G_t = -(∂f/∂v)⁺ ∂f/∂d`` (how the outputs the model
assigns to the task poses move with the parameters), for the length outputs:
per task pose the root of the summed variances (the RMS length of the
position error vector), then the RMS and the max over the task poses, in the
mechanism's length unit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import DomainError, UserError, describe_rows
from .accuracy import output_sensitivities
from .common import column_scale, lapack, svd_of
from .data import Measurements, from_arrays
from .parameters import resolve_free, sigma_in_mechanism_units
from .problem import CalibrationProblem
from .rank import decide_rank
from .solver import SolverOptions

__all__ = ["Indices", "TaskUncertainty", "Observability", "observability", "candidate_scale",
           "candidates_from_targets", "check_workspace", "indices_of", "pose_jacobians"]

#: Singular values of the scaled ``J`` below this times the largest are zero (the solver's default).
RCOND = SolverOptions.rcond
#: At most this many task poses (G is ``(n, q, p)``: bounded memory).
MAX_TASK_POSES = 200_000


@dataclass(frozen=True)
class Indices:
    """Observability indices of one whitened Jacobian in one set of coordinates.

    Attributes
    ----------
    singular_values : ndarray (p,)
        Of the whitened ``J``, descending.
    rank : int
        The numerical rank (decided on the scaled ``J``).
    calibrability : float
        ``C = cond(JᵀJ) = (σ_max / σ_min)²``; ``inf`` if rank deficient.
    o1, o2, o3, o4, o5 : float
        ``(prod σ_k)^(1/p)`` (the geometric mean: D-optimality), ``σ_min / σ_max``,
        ``σ_min``, ``σ_min² / σ_max`` (noise amplification), ``1 / Σ(1 / σ_k)``;
        all 0 if rank deficient.
    """

    singular_values: np.ndarray
    rank: int
    calibrability: float
    o1: float
    o2: float
    o3: float
    o4: float
    o5: float

    @property
    def full_rank(self) -> bool:
        return self.rank == self.singular_values.size

    def as_dict(self) -> dict:
        """``{"C": ..., "O1": ..., ..., "O5": ...}``."""
        return {"C": self.calibrability, "O1": self.o1, "O2": self.o2, "O3": self.o3, "O4": self.o4,
                "O5": self.o5}


def indices_of(singular_values, rank: int) -> Indices:
    """The indices of singular values ``(p,)`` (descending) of rank ``rank``."""
    s = np.asarray(singular_values, dtype=float)
    if s.size == 0 or rank < s.size or not s[-1] > 0:
        return Indices(s, int(min(rank, s.size)), float("inf"), 0.0, 0.0, 0.0, 0.0, 0.0)
    top, low = float(s[0]), float(s[-1])
    return Indices(s, int(rank), (top / low) ** 2, float(np.exp(np.mean(np.log(s)))), low / top, low,
                   low * low / top, float(1.0 / np.sum(1.0 / s)))


@dataclass(frozen=True)
class TaskUncertainty:
    """Predicted positioning uncertainty (1 sigma) over task poses, length outputs.

    Attributes
    ----------
    rms, max : float
        RMS and max over the task poses of each pose's error length, in ``unit``;
        ``inf`` when the pose set does not determine the parameters.
    per_pose : ndarray (n_task,)
        Each task pose's ``sqrt(trace(G C_d Gᵀ))``.
    unit : str
        The mechanism's length unit.
    """

    rms: float
    max: float
    per_pose: np.ndarray
    unit: str


@dataclass(frozen=True)
class Observability:
    """Observability of a pose set at a design, for the free parameters.

    Attributes
    ----------
    parameter_names : tuple of str
        The free parameters, in order (the columns of ``J``).
    parameter_units : tuple of str
    n_poses, n_equations : int
    own, scaled : Indices
        In the parameters' own units and with the columns scaled by ``scale``.
    scale : ndarray (p_free,)
        The column scaling ``D`` (scaled parameter = parameter / D).
    scale_given : bool
        Whether ``scale`` was passed in (else: unit-norm columns of this set).
    task : TaskUncertainty or None
    weighted : bool
        Whether ``sigma`` weighted the constraints (else unit weights: the
        absolute indices and the task uncertainty are for a standard deviation
        of 1 in the mechanism's units).
    """

    parameter_names: tuple
    parameter_units: tuple
    n_poses: int
    n_equations: int
    own: Indices
    scaled: Indices
    scale: np.ndarray
    scale_given: bool
    task: TaskUncertainty | None
    weighted: bool


def pose_jacobians(problem: CalibrationProblem, d) -> np.ndarray:
    """Whitened Jacobian of the free parameters per pose ``(n, m, p_free)``, as the problem builds it.

    The rows each pose contributes to :meth:`CalibrationProblem.linearize`
    (weights, per-pose whitening, variable projection of unmeasured outputs);
    a pose with fewer equations (unmeasured outputs) has its last rows zero.
    Stacked and QR-factored they give the problem's triangular factor.
    """
    d = np.asarray(d, dtype=float)
    n, m = problem.data.n, problem.mechanism.shape["m"]
    out = np.zeros((n, m, int(problem.free.sum())))
    for sl, _, _, Jw in problem.whitened_rows(d):
        out[sl, :Jw.shape[1]] = Jw[:, :, problem.free]
    return out


def design_values(mechanism, d) -> np.ndarray:
    """``d`` checked (``(p,)``, finite), or the nominal design for None."""
    if d is None:
        return mechanism.nominal.copy()
    d = np.asarray(d, dtype=float)
    if d.shape != mechanism.nominal.shape or not np.isfinite(d).all():
        raise UserError(f"expected {mechanism.nominal.size} finite values", key="d")
    return d.copy()


def checked_measurements(data, key) -> Measurements:
    """``data`` if it is a non-empty Measurements (else a UserError at ``key``)."""
    if not isinstance(data, Measurements):
        raise UserError("expected Measurements (see mechcal.read_measurements or "
                        "mechcal.core.observability.candidates_from_targets)", key=key)
    if data.n == 0:
        raise UserError("no poses", data.source, key=key)
    return data


def full_outputs(mechanism, d, data) -> np.ndarray:
    """The outputs of ``data``, unmeasured ones (NaN) from the forward kinematics at ``d``."""
    V = data.V
    if np.isfinite(V).all():
        return V
    return np.where(np.isfinite(V), V, mechanism.forward(d, data.S))


def check_workspace(mechanism, d, data: Measurements, what: str = "candidate poses") -> None:
    """Raise a UserError naming the poses (by label) outside the model's domain at ``d``."""
    try:
        mechanism.check_domain(d, data.S, full_outputs(mechanism, d, data))
    except DomainError as exc:
        raise _outside(mechanism, d, what, data.pose[np.asarray(exc.poses, dtype=int)], data.source) from None


def _outside(mechanism, d, what, labels, where) -> UserError:
    at = "nominal" if np.array_equal(d, mechanism.nominal) else "given"
    return UserError(f"{len(labels)} {what} outside the workspace of {mechanism.name} at the {at} design "
                     f"(unreachable or on another assembly branch): poses {describe_rows(labels)}", where)


def candidates_from_targets(mechanism, targets, *, d=None, pose=None, unmeasured=None,
                            source: str = "<targets>") -> Measurements:
    """Candidate poses from target outputs: the inputs from the inverse kinematics at ``d``.

    Parameters
    ----------
    mechanism : Mechanism
    targets : array_like (n, q)
        Target outputs in the mechanism's units (e.g.
        :func:`mechcal.simulation.random_targets`, ``grid``, or a hexapod's
        ``random_poses``); outputs the mechanism lists in ``derived_outputs``
        may be NaN (they are what the nominal machine reads there).
    d : array_like (p,), optional
        The design (default: the nominal).
    pose : array_like of int (n,), optional
        Pose labels (default 0 ... n-1).
    unmeasured : sequence of str, optional
        Outputs a calibration on these poses will not measure (self-calibration):
        their columns become NaN.
    source : str
        Named in messages.

    Raises
    ------
    UserError
        A target of the wrong shape or not finite, one outside the workspace
        (naming the rows), a mechanism without inverse kinematics.
    """
    d = design_values(mechanism, d)
    names = mechanism.output_names
    T = np.array(targets, dtype=float, ndmin=2)
    if T.ndim != 2 or T.shape[1] != len(names):
        raise UserError(f"targets: expected shape (n, {len(names)}) ({', '.join(names)}), got "
                        f"{np.shape(targets)}", source)
    labels = np.arange(T.shape[0]) if pose is None else np.asarray(pose)
    if labels.shape != (T.shape[0],):
        raise UserError(f"pose: expected {T.shape[0]} labels, got shape {labels.shape}", source)
    derived = np.isin(names, tuple(mechanism.derived_outputs))
    bad = ~np.isfinite(T) & ~derived
    if bad.any():
        rows, cols = np.nonzero(bad)
        raise UserError(f"target {names[cols[0]]!r} is not finite at poses "
                        f"{describe_rows(labels[np.unique(rows)])}", source)
    try:
        S = np.asarray(mechanism.inverse(d, T), dtype=float)
        V = np.where(np.isfinite(T), T, mechanism.forward(d, S) if (~np.isfinite(T)).any() else T)
    except DomainError as exc:
        raise _outside(mechanism, d, "candidate target(s)", labels[np.asarray(exc.poses, dtype=int)],
                       source) from None
    except NotImplementedError:
        raise UserError(f"{mechanism.name} has no inverse kinematics: give candidate poses with "
                        f"their inputs", source) from None
    data = from_arrays(mechanism, S, V, pose=labels, source=source)
    check_workspace(mechanism, d, data, "candidate targets")
    if unmeasured:
        unknown = [n for n in unmeasured if n not in names]
        if unknown:
            raise UserError(f"unknown output {unknown[0]!r} (outputs: {', '.join(names)})",
                            key="unmeasured")
        absent = tuple(n for n in names if n in set(unmeasured))
        V = data.V.copy()
        V[:, [names.index(n) for n in absent]] = np.nan
        data = replace(data, V=V, unmeasured=absent)
    return data


def design_problem(mechanism, data, mask, sigma) -> CalibrationProblem:
    """The calibration problem of ``data`` (``sigma`` in the data's units), errors located there."""
    try:
        return CalibrationProblem(mechanism, data, mask, sigma_in_mechanism_units(mechanism, sigma, data))
    except UserError as exc:
        raise exc.located(data.source) from None


def _check_scale(scale, pf) -> np.ndarray:
    D = np.asarray(scale, dtype=float)
    if D.shape != (pf,) or not (np.isfinite(D).all() and (D > 0).all()):
        raise UserError(f"expected {pf} positive finite column scales (one per free parameter), got "
                        f"shape {D.shape}", key="scale")
    return D


def task_uncertainty(mechanism, d, task: Measurements, free, R, scale, rank) -> TaskUncertainty:
    """Positioning uncertainty over ``task`` from ``cov = (RᵀR)⁻¹`` of the free parameters.

    Computed in scaled coordinates (``R D``, ``G D``: the same product, better
    conditioned): per pose ``|R_s⁻ᵀ G_sᵀ|²`` summed over the length outputs.
    """
    unit = mechanism.length_unit
    if task.n > MAX_TASK_POSES:
        raise UserError(f"{task.n} task poses; at most {MAX_TASK_POSES}", task.source, key="task")
    V = full_outputs(mechanism, d, task)
    G = output_sensitivities(mechanism, d, task.S, V, free) * scale      # (n, q_len, p_free)
    if G.shape[1] == 0:
        raise UserError(f"{mechanism.name} has no length outputs: no positioning uncertainty",
                        key="task")
    if rank < R.shape[1]:
        per = np.full(task.n, np.inf)
        return TaskUncertainty(float("inf"), float("inf"), per, unit)
    Rs = R * scale
    rhs = G.reshape(-1, G.shape[2]).T                                # (p, n q)
    X = lapack().dtrtrs(Rs, rhs, lower=0, trans=1)[0]               # R_s⁻ᵀ G_sᵀ
    var = np.einsum("kj,kj->j", X, X).reshape(G.shape[:2]).sum(axis=1)
    per = np.sqrt(var)
    return TaskUncertainty(float(np.sqrt(np.mean(var))), float(per.max()), per, unit)


def observability(mechanism, data_or_candidates, *, free=None, fixed=None, sigma=None, task=None,
                  scale=None, d=None) -> Observability:
    """Observability indices of a pose set (and the positioning uncertainty it predicts).

    Parameters
    ----------
    mechanism : Mechanism
    data_or_candidates : Measurements
        The poses: a calibration data set, or candidates
        (:func:`candidates_from_targets`); the outputs at the nominal design
        are enough.  Unmeasured outputs (self-calibration) are eliminated per
        pose as in the calibration.
    free, fixed : optional
        The free parameters, as for :func:`mechcal.calibrate` (default all).
    sigma : dict, optional
        Standard deviation per channel, in the data's units (default: unit weights).
    task : Measurements, optional
        Task poses over which to predict the positioning uncertainty.
    scale : ndarray (p_free,), optional
        Column scaling for the scaled indices (default: unit-norm columns of this
        set); pass :func:`candidate_scale` of the full candidate set to compare subsets.
    d : array_like (p,), optional
        The design (default: the nominal).

    Returns
    -------
    Observability

    Raises
    ------
    UserError
        Bad arguments, poses outside the workspace (naming them), unusable weights.
    """
    data = checked_measurements(data_or_candidates, "data")
    d = design_values(mechanism, d)
    mask = resolve_free(mechanism, free, fixed)
    check_workspace(mechanism, d, data, "poses")
    problem = design_problem(mechanism, data, mask, sigma)
    try:
        R = problem.linearize(d).R
    except UserError as exc:
        raise exc.located(data.source) from None
    pf = R.shape[1]
    D = column_scale(R) if scale is None else _check_scale(scale, pf)
    own = svd_of(R)[1]
    scaled = svd_of(R * D)[1]
    rank = decide_rank(scaled, RCOND).rank
    unc = None
    if task is not None:
        task = checked_measurements(task, "task")
        check_workspace(mechanism, d, task, "task poses")
        unc = task_uncertainty(mechanism, d, task, mask, R, D, rank)
    names = tuple(n for n, f in zip(mechanism.parameter_names, mask) if f)
    units = tuple(u for u, f in zip(mechanism.parameter_units, mask) if f)
    return Observability(names, units, data.n, problem.n_equations, indices_of(own, rank),
                         indices_of(scaled, rank), D, scale is not None, unc, sigma is not None)


def candidate_scale(mechanism, candidates, *, free=None, fixed=None, sigma=None, d=None) -> np.ndarray:
    """The column scaling of the full candidate set at the design (unit-norm columns of its ``J``).

    Subsets scaled by it are compared on one yardstick: their indices (and
    so their ranking) do not depend on which subset set the scale.
    """
    return observability(mechanism, candidates, free=free, fixed=fixed, sigma=sigma, d=d).scale

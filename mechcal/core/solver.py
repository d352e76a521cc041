"""Gauss-Newton with the SVD of the column-scaled Jacobian (docs/method.md).

In iteration ``i`` the paper solves ``J_iᵀJ_i δd_i = J_iᵀ δr_i`` through
``J_iᵀJ_i = U_i S_i V_iᵀ``, ``y_i = V_iᵀ δd_i``, ``S_i y_i = U_iᵀ J_iᵀ δr_i``.
Here ``J_i`` is column-scaled (unit-norm columns) and the SVD is taken of its
triangular factor ``R_i``: ``R_i = W Σ V_iᵀ`` gives ``S_i = Σ²`` and the same
``V_i`` without squaring the condition number.  Components whose singular
value falls below ``rcond · σ_max`` are left at zero: the minimum-norm member
of the solution family.
"""

from __future__ import annotations

import enum
import functools
import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import DomainError, checkpoint
from .common import column_scale, lapack, svd_of
from .problem import CalibrationProblem, Linearization
from .rank import decide_rank

#: A rejected step that predicted a decrease below this fraction of the cost was at the optimum ...
ATOP = 1e-8
#: ... or below this fraction of what moving the parameters by one standard error costs
#: (``cost / dof``): the solution is then within a few per cent of a standard error of it.
ATOP_STATISTICAL = 1e-3

#: The ``mechcal`` logger's child for the solver: debug lines per Gauss-Newton iteration.
log = logging.getLogger("mechcal.solver")


@dataclass(frozen=True)
class SolverOptions:
    """Settings of the Gauss-Newton solve, with their defaults (the one place they are written).

    Ranges are checked where users give them (``mechcal.settings``): the
    pipeline's ``solver:`` block and :func:`mechcal.calibrate`'s keywords.

    Attributes
    ----------
    max_iterations : int
        Iteration limit.
    ftol : float
        Stop when the relative change of the residual sum of squares is below ``ftol``.
    xtol : float
        Stop when the scaled step is below ``xtol`` relative to the scaled parameters.
    rcond : float
        Singular values of the scaled ``J`` below ``rcond * max`` count as zero.
    scaling : {'columns', 'none'}
        Column scaling of ``J`` for the SVD (unit-norm columns) or none.
    chunk_size : int
        Poses linearised at a time (memory is proportional to it, not to n).
    outlier_factor : float
        Gross-error check at the start values (0 disables it; not applied with
        a robust loss, which fits around such poses).
    loss : str
        ``linear`` (least squares) or a robust loss of :mod:`mechcal.core.robust`.
    loss_scale : 'auto' or float
        The loss's scale: ``auto`` (k times the residuals' robust scale) or a
        number in multiples of the stated sigma.
    """

    max_iterations: int = 20
    ftol: float = 1e-10
    xtol: float = 1e-10
    rcond: float = 1e-10
    scaling: str = "columns"
    chunk_size: int = 50_000
    outlier_factor: float = 100.0
    loss: str = "linear"
    loss_scale: float | str = "auto"


@dataclass(frozen=True)
class IterationInfo:
    """What the per-iteration callback of :func:`gauss_newton` receives.

    Attributes
    ----------
    iteration : int
        0 for the start values, k after k accepted steps.
    d : ndarray (p,)
    cost : float
        The objective: the whitened residual sum of squares, or a robust loss's cost.
    step_norm : float
        Norm of the scaled step that led here (0 at the start).
    rank : int
    condition : float
        Ratio of the largest to the smallest singular value of the scaled ``J`` (inf if singular).
    """

    iteration: int
    d: np.ndarray
    cost: float
    step_norm: float
    rank: int
    condition: float


class Status(enum.IntEnum):
    """Why the iterations stopped (``Result.status``)."""

    MAX_ITERATIONS = 0
    DEVIATIONS_STALLED = 1
    SMALL_STEP = 2
    DEVIATIONS_INCREASED = 3

    @property
    def message(self) -> str:
        return {
            0: "iteration limit reached before convergence",
            1: "converged: the deviations stopped decreasing (relative change below ftol)",
            2: "converged: the step fell below xtol",
            3: "stopped: the last step increased the deviations and was rejected",
        }[int(self)]


@dataclass(frozen=True)
class StepSVD:
    """The SVD of one iteration's scaled system.

    Attributes
    ----------
    scale : ndarray (pf,)
        Column scaling ``D``: scaled parameter = parameter / D.
    sigma : ndarray (pf,)
        Singular values of the scaled ``J`` (descending); ``S_i = sigma**2``.
    V : ndarray (pf, pf)
        Right singular vectors (columns), in scaled coordinates.
    R : ndarray (pf, pf)
        Triangular factor of ``J`` (own units); ``sigma_raw`` comes from it.
    rank : int
        The numerical rank (:func:`mechcal.core.rank.decide_rank`: rounding,
        gaps, and the structure at the nominal design).
    rhs : ndarray (pf,)
        ``Σ⁻¹ Uᵀ Jᵀ δr`` for the first ``rank`` components, zero for the rest:
        the least-squares (minimum-norm) step is ``y = rhs``.
    """

    scale: np.ndarray
    sigma: np.ndarray
    V: np.ndarray
    R: np.ndarray
    rank: int
    rhs: np.ndarray
    rank_rule: str = "full"
    rank_text: str = "full rank"

    @functools.cached_property
    def sigma_raw(self) -> np.ndarray:
        """Singular values of ``J`` in the parameters' own units."""
        return lapack().dgesdd(self.R, compute_uv=0)[1]

    @property
    def predicted_decrease(self) -> float:
        """Decrease of the residual sum of squares that the full step predicts."""
        g = self.rhs[:self.rank] * self.sigma[:self.rank]
        return float(g @ g)

    def step(self, y=None) -> np.ndarray:
        """Parameter step ``δd`` (own units) for the components ``y`` (default: least squares)."""
        if y is None:
            y = self.rhs
        return self.scale * (self.V @ y)

    @property
    def y(self) -> np.ndarray:
        """Least-squares components ``y_i = V_iᵀ δd_i`` (scaled), null components zero."""
        return self.rhs


def decompose(lin: Linearization, rcond: float, scaling: str = "columns",
              rank_cap: int | None = None) -> StepSVD:
    """SVD of the (scaled) linearised system; ``rank_cap``: the rank at the nominal design."""
    R = lin.R
    pf = R.shape[1]
    scale = column_scale(R, scaling)
    W, sigma, Vt = svd_of(R * scale)
    decision = decide_rank(sigma, rcond, rank_cap)
    rank = decision.rank
    rhs = np.zeros(pf)
    rhs[:rank] = -(W[:, :rank].T @ lin.qtf) / sigma[:rank]
    return StepSVD(scale, sigma, Vt.T, R, rank, rhs, decision.rule, decision.text)


@dataclass(frozen=True)
class Iterate:
    """One point of the iteration history: ``d_i`` and its linearisation and SVD."""

    d: np.ndarray
    lin: Linearization
    svd: StepSVD


def _report(callback, i, d, lin, svd, step_norm):
    sig = svd.sigma
    cond = float(sig[0] / sig[-1]) if sig.size and sig[-1] > 0 else float("inf")
    log.debug("iteration %d: cost %.6g, step %.3g, rank %d, condition %.3g", i, lin.cost,
              step_norm, svd.rank, cond)
    if callback is not None:
        callback(IterationInfo(i, d.copy(), float(lin.cost), float(step_norm), int(svd.rank), cond))


def gauss_newton(problem: CalibrationProblem, d0, options: SolverOptions | None = None, *,
                 steps=None, lin0=None, svd0: StepSVD | None = None, callback: Callable | None = None,
                 rank_cap: int | None = None):
    """Iterate ``d_{i+1} = d_i + δd_i`` from ``d0`` while the deviations decrease.

    Parameters
    ----------
    options : SolverOptions
        Iteration limit, tolerances, ``rcond`` and scaling (``chunk_size`` and
        ``outlier_factor`` belong to the problem and the caller).
    steps : callable, optional
        ``steps(i, svd) -> y`` overrides the components of step ``i`` (used by the
        weak-subspace stage); by default the least-squares components.
    lin0, svd0 : Linearization, StepSVD, optional
        The linearisation at ``d0`` and its decomposition, if the caller has them already.
    callback : callable, optional
        Called with an :class:`IterationInfo` at the start values and after
        every accepted step (the ``mechcal.solver`` logger says the same at
        debug level).
    rank_cap : int, optional
        The rank at the nominal design: no iterate has a larger one (near
        redundancies away from the design stay redundancies).

    Returns
    -------
    history : list of Iterate
        ``history[0]`` is ``d0``; the last entry is the solution.
    status : Status
    nfev : int
        Number of linearisations (each evaluates ``f`` and ``df/dd`` on all poses).
    """
    options = SolverOptions() if options is None else options
    max_iterations, ftol, xtol = options.max_iterations, options.ftol, options.xtol
    rcond, scaling = options.rcond, options.scaling
    free = problem.free
    d = np.array(d0, dtype=float)
    lin = problem.linearize(d) if lin0 is None else lin0
    svd = decompose(lin, rcond, scaling, rank_cap) if svd0 is None else svd0
    history = [Iterate(d, lin, svd)]
    _report(callback, 0, d, lin, svd, 0.0)
    nfev = 1
    status = Status.MAX_ITERATIONS
    floor = problem.rss_floor
    for i in range(max_iterations):
        if steps is None and (svd.predicted_decrease <= ftol * lin.rss or lin.rss <= floor):
            status = Status.DEVIATIONS_STALLED     # at the optimum: no step would help
            break
        checkpoint("solving")
        y = None if steps is None else steps(i, svd)
        delta = svd.step(y)
        d_new, lin_new, tries = _take_step(problem, d, delta, halve=steps is None)
        nfev += tries
        # Relative change below ftol, or both at the level rounding alone produces (an
        # exact fit, where the relative change of rounding noise is O(1), not small).
        # The cost: the residual sum of squares, or a robust loss's (the same for least squares).
        stalled = (abs(lin.cost - lin_new.cost) <= ftol * max(lin_new.cost, 1e-300)
                   or max(lin.cost, lin_new.cost) <= floor)
        if steps is None and lin_new.cost > lin.cost:
            # Keep the better point.  An increase within ftol is rounding at the optimum; so is
            # one after a step that could gain at most ATOP of the cost, or a thousandth of a
            # standard error's worth: the Gauss-Newton model is exact only to about that where
            # the whitening depends on d (implicit constraints) or the poses are re-solved
            # (unmeasured outputs).
            dof = max(problem.n_equations - svd.rank, 1)
            at_top = svd.predicted_decrease <= max(ATOP, ATOP_STATISTICAL / dof) * lin.cost
            status = Status.DEVIATIONS_STALLED if stalled or at_top else Status.DEVIATIONS_INCREASED
            break
        step_s, d_s = delta / svd.scale, d_new[free] / svd.scale
        step_norm = float(np.sqrt(step_s @ step_s))
        small = step_norm <= xtol * (np.sqrt(d_s @ d_s) + xtol)
        d, lin = d_new, lin_new
        svd = decompose(lin, rcond, scaling, rank_cap)
        history.append(Iterate(d, lin, svd))
        _report(callback, len(history) - 1, d, lin, svd, step_norm)
        if small:
            status = Status.SMALL_STEP
            break
        if stalled:
            status = Status.DEVIATIONS_STALLED
            break
    return history, status, nfev


def _take_step(problem, d, delta, halve=True, max_halvings=10):
    """``d + delta`` and its linearisation; halve the step while poses leave the domain.

    A full Gauss-Newton step from far away can carry some poses out of the
    model's domain (e.g. an arccos argument past 1) although the solution lies
    inside it; shorter steps in the same direction are tried before giving up.
    """
    for k in range(max_halvings + 1):
        d_new = d.copy()
        d_new[problem.free] += delta
        try:
            return d_new, problem.linearize(d_new), k + 1
        except DomainError:
            if not halve or k == max_halvings:
                raise
            delta = delta / 2
    raise AssertionError("unreachable")  # pragma: no cover

"""Gauss-Newton with the SVD of the column-scaled Jacobian, with step control (docs/method.md).

In iteration ``i`` the paper solves ``J_iᵀJ_i δd_i = J_iᵀ δr_i`` through
``J_iᵀJ_i = U_i S_i V_iᵀ``, ``y_i = V_iᵀ δd_i``, ``S_i y_i = U_iᵀ J_iᵀ δr_i``.
Here ``J_i`` is column-scaled (unit-norm columns) and the SVD is taken of its
triangular factor ``R_i``: ``R_i = W Σ V_iᵀ`` gives ``S_i = Σ²`` and the same
``V_i`` without squaring the condition number.  Components whose singular
value falls below ``rcond · σ_max`` are left at zero: the minimum-norm member
of the solution family.

That Gauss-Newton step is tried first in every iteration and taken unchanged
whenever it lowers the cost; where it does not (a start far from the machine),
Levenberg-Marquardt damping (or a dogleg trust region) on the same SVD finds a
step that does (:mod:`mechcal.core.step_control`, whose rules the batched
solver of Monte Carlo shares).
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import DomainError, checkpoint
from . import step_control as sc
from .decomposition import StepSVD, decompose
from .problem import CalibrationProblem, Linearization, SolveState
from .step_control import ATOP, ATOP_STATISTICAL, STEP_CONTROLS, Damping  # noqa: F401 (re-exported)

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
    step_control : {'dogleg', 'lm'}
        What follows a Gauss-Newton step that raised the cost: a dogleg trust
        region (the default) or Levenberg-Marquardt damping, both on the SVD
        (docs/method.md, "Step control", says why the dogleg).
    initial : {'auto', 'design'}
        The start: the design, or (``auto``) the design with its frames
        (base frame, tool points) estimated in closed form first, where the
        mechanism declares them; ``calibrate(d0=...)`` overrides either.
    """

    max_iterations: int = 100
    ftol: float = 1e-10
    xtol: float = 1e-10
    rcond: float = 1e-10
    scaling: str = "columns"
    chunk_size: int = 50_000
    outlier_factor: float = 100.0
    loss: str = "linear"
    loss_scale: float | str = "auto"
    step_control: str = "dogleg"
    initial: str = "auto"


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
    damping: float = 0.0


class Status(enum.IntEnum):
    """Why the iterations stopped (``Result.status``; docs/results.md lists the codes)."""

    MAX_ITERATIONS = 0
    DEVIATIONS_STALLED = 1
    SMALL_STEP = 2
    #: The undamped solver's stop (no step control); no longer produced, kept for older results.
    DEVIATIONS_INCREASED = 3
    DAMPING_LIMIT = 4
    NO_DESCENT = 5

    @property
    def message(self) -> str:
        return {
            0: "iteration limit reached before convergence",
            1: "converged: the deviations stopped decreasing (relative change below ftol)",
            2: "converged: the step fell below xtol",
            3: "stopped: the last step increased the deviations and was rejected",
            4: "not converged: the damping reached its limit without finding a step that lowers the cost",
            5: "not converged: no descent found (even the shortest damped steps raise the cost, although "
               "the linearised model predicts a decrease: a Jacobian that does not match the "
               "constraints, or a cost that is not smooth here)",
        }[int(self)]

    @property
    def converged(self) -> bool:
        return self in (Status.DEVIATIONS_STALLED, Status.SMALL_STEP)


@dataclass(frozen=True)
class Iterate:
    """One point of the iteration history: ``d_i`` and its linearisation and SVD."""

    d: np.ndarray
    lin: Linearization
    svd: StepSVD
    #: The damping of the step that led here: 0 for a Gauss-Newton step (λ, or the trust radius).
    damping: float = 0.0


def _report(callback, i, d, lin, svd, step_norm, damping=0.0):
    sig = svd.sigma
    cond = float(sig[0] / sig[-1]) if sig.size and sig[-1] > 0 else float("inf")
    log.debug("iteration %d: cost %.6g, step %.3g, rank %d, condition %.3g, damping %.3g", i, lin.cost,
              step_norm, svd.rank, cond, damping)
    if callback is not None:
        callback(IterationInfo(i, d.copy(), float(lin.cost), float(step_norm), int(svd.rank), cond,
                               float(damping)))



def gauss_newton(problem: CalibrationProblem, d0, options: SolverOptions | None = None, *,
                 state: SolveState | None = None, steps=None, lin0=None, svd0: StepSVD | None = None,
                 callback: Callable | None = None, rank_cap: int | None = None):
    """Iterate ``d_{i+1} = d_i + δd_i`` from ``d0`` until converged, with step control.

    Parameters
    ----------
    options : SolverOptions
        Iteration limit, tolerances, ``rcond``, scaling and step control
        (``chunk_size`` and ``outlier_factor`` belong to the problem and the caller).
    state : SolveState, optional
        The solve's state (estimated outputs, damping); a fresh one by default.
    steps : callable, optional
        ``steps(i, svd) -> y`` overrides the components of step ``i`` (the
        weak-subspace stage): every such step is taken, never damped.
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
    state = problem.new_state() if state is None else state
    if state.damping is None:
        state.damping = Damping.start(options.step_control)
    d = np.array(d0, dtype=float)
    lin = problem.linearize(d, state) if lin0 is None else lin0
    svd = decompose(lin, options.rcond, options.scaling, rank_cap) if svd0 is None else svd0
    history = [Iterate(d, lin, svd)]
    _report(callback, 0, d, lin, svd, 0.0)
    solve = _Solve(problem, state, options)
    status = Status.MAX_ITERATIONS
    for i in range(options.max_iterations):
        if steps is None and sc.at_optimum(svd.predicted_decrease, lin.rss, options.ftol, solve.floor):
            status = Status.DEVIATIONS_STALLED     # at the optimum: no step would help
            break
        checkpoint("solving")
        if steps is not None:
            delta = svd.step(steps(i, svd))
            d_new, lin_new, _, tries = _take_step(problem, state, d, delta, halve=False)
            solve.nfev += tries
            undamped, used = True, 0.0
        else:
            outcome = solve.step(d, lin, svd)
            if isinstance(outcome, Status):
                status = outcome
                break
            d_new, lin_new, delta, used = outcome
            undamped = used == 0.0
        step_s, d_s = delta / svd.scale, d_new[problem.free] / svd.scale
        step_norm = float(np.sqrt(step_s @ step_s))
        # Convergence is decided on undamped steps only: a damped step is short by design.
        small = undamped and bool(sc.small_step(step_norm, np.sqrt(d_s @ d_s), options.xtol))
        stalled = undamped and bool(sc.stalled(lin.cost, lin_new.cost, options.ftol, solve.floor))
        d, lin = d_new, lin_new
        svd = decompose(lin, options.rcond, options.scaling, rank_cap)
        history.append(Iterate(d, lin, svd, used))
        _report(callback, len(history) - 1, d, lin, svd, step_norm, used)
        if small:
            status = Status.SMALL_STEP
            break
        if stalled:
            status = Status.DEVIATIONS_STALLED
            break
    return history, status, solve.nfev


class _Solve:
    """One solve's step control: the undamped step first, damped trials after it fails."""

    def __init__(self, problem, state, options):
        self.problem, self.state, self.o = problem, state, options
        self.damping = state.damping
        self.floor = problem.rss_floor
        self.nfev = 1

    def step(self, d, lin, svd):
        """``(d_new, lin_new, step, damping used)`` of an accepted step, or the Status that ends the solve."""
        s, h, keep = svd.rotated()
        try_undamped = self.damping.undamped_first(s, h, keep)
        self.domain, self.domain_only = None, True
        if try_undamped[0]:
            try:
                d_new, lin_new, delta, tries = _take_step(self.problem, self.state, d, svd.step())
                self.nfev += tries
                cost_new = lin_new.cost
            except DomainError as exc:
                self.nfev += MAX_HALVINGS + 1
                self.domain, cost_new = exc, np.inf
            if bool(sc.accepted(lin.cost, cost_new)):
                return d_new, lin_new, delta, 0.0
            # At the optimum already: a rejected step that could gain nothing (see step_control).
            dof = max(self.problem.n_equations - svd.rank, 1)
            if self.domain is None and (bool(sc.stalled(lin.cost, cost_new, self.o.ftol, self.floor))
                                        or bool(sc.at_top(svd.predicted_decrease, lin.cost, dof))):
                return Status.DEVIATIONS_STALLED
            self.domain_only = self.domain is not None
            self.damping.engage(s, h, keep)
        return self._damped(d, lin, svd, s, h, keep)

    def _damped(self, d, lin, svd, s, h, keep):
        free, damping = self.problem.free, self.damping
        d_norm = float(np.linalg.norm(d[free] / svd.scale))
        for _ in range(sc.MAX_TRIALS):
            u = damping.step(s, h, keep)
            pred, norm = sc.predicted_decrease(s, h, u), sc.step_norm(u)
            delta = svd.step(u[0])
            d_new = d.copy()
            d_new[free] += delta
            self.nfev += 1
            try:
                lin_new = self.problem.linearize(d_new, self.state)
                cost_new = lin_new.cost
            except DomainError as exc:
                self.domain, cost_new = exc, np.inf
            else:
                self.domain_only = False
            cost_new = np.array([cost_new])
            ok = sc.accepted(lin.cost, cost_new)
            with np.errstate(divide="ignore", invalid="ignore"):
                rho = (lin.cost - cost_new) / pred
            used = float(damping.value[0])
            damping.update(ok, rho, norm)
            if ok[0]:
                return d_new, lin_new, delta, used
            if bool(sc.small_step(norm, d_norm, self.o.xtol)[0]) or not pred[0] > 0:
                return self._failed(Status.NO_DESCENT)
            if damping.at_limit(s, h, keep)[0]:
                break
        return self._failed(Status.DAMPING_LIMIT)

    def _failed(self, status):
        # Every trial left the model's domain: the poses that did are the news, as without damping.
        if self.domain is not None and self.domain_only:
            raise self.domain
        return status


#: Halvings of an undamped step whose poses leave the model's domain.
MAX_HALVINGS = 10


def _take_step(problem, state, d, delta, halve=True, max_halvings=MAX_HALVINGS):
    """``(d + delta, its linearisation, delta, evaluations)``; halve the step while poses leave the domain.

    A full Gauss-Newton step from far away can carry some poses out of the
    model's domain (e.g. an arccos argument past 1) although the solution lies
    inside it; shorter steps in the same direction are tried before giving up.
    """
    for k in range(max_halvings + 1):
        d_new = d.copy()
        d_new[problem.free] += delta
        try:
            return d_new, problem.linearize(d_new, state), delta, k + 1
        except DomainError:
            if not halve or k == max_halvings:
                raise
            delta = delta / 2
    raise AssertionError("unreachable")  # pragma: no cover


__all__ = ["SolverOptions", "IterationInfo", "Status", "StepSVD", "decompose", "Iterate", "gauss_newton",
           "STEP_CONTROLS"]

"""Is the fit good?  Every calibration is judged after the solve, on a robust scale.

The whitened residuals (residuals divided by their stated standard deviation)
of a fit that explains its data are standard normal.  Their robust scale
``s = 1.4826 · median |r| · √(N / (N - rank))`` (the MAD, corrected for the
parameters fitted) is about 1 then, whatever a few outliers do.  Three
verdicts, with these thresholds:

``explains``
    ``s <= 1 + max(0.25, 3.5 / √dof)`` where sigma was stated (noise alone
    stays below with probability far above 99 %), no outlying pose, converged.
    Without a stated sigma the residuals cannot be compared with a noise
    level; the verdict then says so and judges the rest.
``warning`` (model error or outliers; the result stands)
    ``s`` above that but at most ``FAIL_SCALE`` (10); or outlying poses; or
    the iterations did not converge.
``fails`` (the result does not deserve to be used)
    ``s > FAIL_SCALE``: residuals tens of times the stated noise; or residuals
    (robust scale, in length) above ``FAIL_EXTENT`` (1 %) of the extent of the
    measured lengths, with or without sigma: no machine is calibrated to that;
    or the fit is no better than the nominal design while the nominal does not
    explain the data either; or fewer than ``MIN_DOF`` degrees of freedom are
    left (the residuals then say nothing about the fit).

Outlying poses, for every fit: a pose whose largest whitened residual exceeds
``t · s`` with ``t = Φ⁻¹(1 - 0.01 / (2N))`` (at least 3.5): a false alarm in
one fit in a hundred over all N residuals of Gaussian noise.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import describe_rows
from .robust import robust_scale

FAIL_SCALE = 10.0
FAIL_EXTENT = 0.01
MIN_DOF = 5
#: Relative cost decrease below which a fit is "no better than the nominal design".
NO_BETTER = 0.01


@dataclass(frozen=True)
class Verdict:
    """What the post-fit check found.

    Attributes
    ----------
    code : str
        ``"explains"``, ``"warning"`` or ``"fails"``.
    reasons : tuple of str
        Why, in words (the first one is the main reason).
    scale : float
        The robust scale ``s`` of the whitened residuals (1 for a fit that
        explains data with the stated sigma; the data's units without sigma).
    weighted : bool
        True if sigma was stated (``scale`` is then in multiples of it).
    outliers : ndarray of bool (n,)
        Outlying poses (by row of the data).
    threshold : float
        The outlier threshold ``t`` (in multiples of ``scale``).
    causes : tuple of str
        Likely causes of a failure, where a diagnosis found some.
    """

    code: str
    reasons: tuple
    scale: float
    weighted: bool
    outliers: np.ndarray
    threshold: float
    causes: tuple = field(default=())

    @property
    def ok(self) -> bool:
        return self.code != "fails"

    def text(self) -> str:
        """One line: the verdict and its reasons."""
        words = {"explains": "the fit explains the data", "warning": "the fit stands, with warnings",
                 "fails": "the fit FAILS"}[self.code]
        out = f"{words}: {'; '.join(self.reasons)}"
        if self.causes:
            out += "; likely causes: " + "; ".join(self.causes)
        return out


def with_warning(verdict: Verdict, reason: str) -> Verdict:
    """``verdict`` with one more reason for a warning (a fit that explained its data now warns)."""
    from dataclasses import replace

    code = "warning" if verdict.code == "explains" else verdict.code
    return replace(verdict, code=code, reasons=verdict.reasons + (reason,))


@functools.lru_cache(maxsize=256)
def outlier_threshold(n_residuals: int) -> float:
    """``Φ⁻¹(1 - 0.01 / (2N))``, at least 3.5 (cached: every fit of a study asks for the same ``N``)."""
    from scipy.special import ndtri

    return max(3.5, float(ndtri(1.0 - 0.01 / (2.0 * max(n_residuals, 1)))))


def not_converged_text(status_text: str, cost: float, cost_start: float, initial: str,
                       frames: bool, iteration_limit: bool = False) -> str:
    """What a fit that did not converge says: from where, how far the cost fell, what to try."""
    start = {"design": "the design values", "auto": "the closed-form start (frames estimated)",
             "given": "the given start values"}.get(initial, "its start")
    if np.isfinite(cost_start) and cost_start > 0 and cost < cost_start:
        fell = (f"the cost (whitened sum of squares) fell by {100 * (1 - cost / cost_start):.3g}% "
                f"(from {cost_start:.4g} to {cost:.4g})")
    else:
        fell = f"the cost did not fall (from {cost_start:.4g} to {cost:.4g})"
    advice = ["a start closer to the machine"]
    if iteration_limit:
        advice.append("more iterations ('solver: {max_iterations: N}')")
    if frames and initial != "auto":
        advice.append("'solver: {initial: auto}' (the frames estimated in closed form)")
    advice.append("fewer free parameters ('parameters: {free: identifiable}' or some fixed)")
    return (f"the solver did not converge from {start} ({status_text}): {fell}; try "
            + ", ".join(advice[:-1]) + f" or {advice[-1]}")


def explains_limit(dof: int) -> float:
    """The largest robust scale that noise alone gives (see the module docstring)."""
    return 1.0 + max(0.25, 3.5 / math.sqrt(max(dof, 1)))


def judge(white, pose, *, weighted: bool, rank: int, n_free: int, cost, cost_nominal: float,
          converged: bool, status_text: str, unit: str = "", raw_scale: float = 0.0,
          extent: float = float("inf"), cost_start: float | None = None, initial: str = "design",
          frames: bool = False, priors: int = 0, iteration_limit: bool = False) -> Verdict:
    """Judge a fit from its whitened residuals ``white (n, m)`` at the solution.

    Parameters
    ----------
    pose : ndarray (n,)
        Pose labels, to name outliers.
    weighted : bool
        Whether sigma was stated.
    rank, n_free : int
        The numerical rank and the number of free parameters.
    cost, cost_nominal : float
        The objective at the solution and at the nominal design.
    converged : bool
        Whether the iterations stopped for convergence.
    cost_start, initial : float, str
        The least-squares cost at the start values (as ``cost``) and how they were chosen
        (``design``, ``auto``, ``given``): a fit that did not converge says
        how far it got from there.
    frames : bool
        Whether the mechanism declares frames (then ``initial: auto`` is advice).
    iteration_limit : bool
        The solver stopped at its iteration limit (then more iterations are advice).
    priors : int
        Priors on the parameters: pseudo-equations counted in the degrees of freedom.
    unit : str
        The residuals' unit (for messages).
    raw_scale, extent : float
        The robust scale of the length residuals and the extent of the
        measured lengths (data units).
    """
    white = np.asarray(white, float)
    # NaN pads poses with fewer (projected) equations; priors are equations too.
    finite = np.isfinite(white)
    N = int(finite.sum()) + int(priors)
    dof = N - rank
    s_raw = robust_scale(white)
    s = s_raw * math.sqrt(N / dof) if dof > 0 else float("inf")
    t = outlier_threshold(N)
    per_pose = np.abs(white if finite.all() else np.nan_to_num(white)).max(axis=1) if white.size \
        else np.zeros(0)
    outliers = per_pose > t * s if np.isfinite(s) and s > 0 else np.zeros(per_pose.shape, bool)
    reasons, code = [], "explains"
    scale_text = (f"residuals {s:.3g} times the stated sigma (robust scale)" if weighted
                  else f"residuals of robust scale {s:.3g} {unit} (no sigma given: not compared with a "
                       f"noise level)")
    limit = explains_limit(dof)
    no_better = cost >= (1.0 - NO_BETTER) * cost_nominal
    # Too few for the free parameters, whatever rank an iterate had (a fit that wanders among
    # near-redundant directions drops rank on the way).
    if min(dof, N - n_free) < MIN_DOF:
        code = "fails"
        reasons.append(f"too few poses: {N} equations for {n_free} free parameters leave "
                       f"{min(dof, N - n_free)} degrees of freedom (at least {MIN_DOF} are needed for the "
                       f"residuals to mean anything)")
    if np.isfinite(extent) and extent > 0 and raw_scale > FAIL_EXTENT * extent:
        code = "fails"
        reasons.append(f"residuals of robust scale {raw_scale:.4g} {unit}, {100 * raw_scale / extent:.2g}% "
                       f"of the extent of the measured lengths ({extent:.4g} {unit}): the model cannot "
                       f"explain these data")
    if weighted and s > FAIL_SCALE:
        code = "fails"
        reasons.append(f"{scale_text}: grossly inconsistent with the stated noise")
    if no_better and (not weighted or s > limit) and cost_nominal > 0:
        code = "fails"
        reasons.append("the fit is no better than the nominal design, which does not explain the data "
                       "either")
    if code != "fails" and weighted and s > limit:
        code = "warning"
        reasons.append(f"{scale_text}: more than noise (limit {limit:.3g}): model errors the "
                       f"model lacks, or outliers")
    if not converged:
        # The solver's failure first: the residuals of an unconverged fit say nothing about the data.
        code = "warning" if code == "explains" else code
        reasons.insert(0, not_converged_text(status_text, cost, cost_nominal if cost_start is None
                                             else cost_start, initial, frames, iteration_limit))
    if outliers.any():
        rows = np.flatnonzero(outliers)
        order = rows[np.argsort(-per_pose[rows])]
        if code == "explains":
            code = "warning"
        reasons.append(f"{rows.size} outlying pose(s) (largest whitened residual above {t:.2f} times "
                       f"the robust scale): poses {describe_rows(pose[order])}")
    if code == "explains":
        reasons.insert(0, scale_text + ("" if not weighted else f", within noise (limit {limit:.3g})"))
    return Verdict(code, tuple(reasons), float(s), bool(weighted), outliers, float(t))

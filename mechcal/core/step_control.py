"""Step control: the acceptance, damping, stopping rules of Gauss-Newton, written once for one solve and many.

Every rule here is an array function over a leading batch axis (as scipy keeps
``check_termination`` in one place): the single solver
(:mod:`mechcal.core.solver`) calls them with a batch of one, the batched
solver of Monte Carlo (:mod:`mechcal.core.batch_gauss_newton`) with one row
per data set.  Each route keeps its own linear algebra and hands the rules
the same few quantities, in the rotated, column-scaled coordinates of the
normal matrix ``G = D JᵀJ D = Q diag(s) Qᵀ`` (``s`` descending, the squares of
the scaled singular values; ``Q`` the right singular vectors):

``s``
    the eigenvalues of ``G`` (``sigma²``);
``h``
    ``Qᵀ D Jᵀ F``, the rotated gradient (half the cost's gradient);
``keep``
    the components inside the numerical rank (:mod:`mechcal.core.rank`);
    the others are never moved, damped or not (the minimum-norm member).

**Dogleg** (the default): the Gauss-Newton step ``-h / s`` inside the trust
radius, else the dogleg path from the Cauchy point toward it, cut at the
radius.  **Levenberg-Marquardt**: the step ``u = -h / (s + λ)``; with unit-norm
columns ``λ I`` in scaled coordinates is Marquardt's ``λ diag(JᵀJ)``.

The undamped step comes first: in every iteration the Gauss-Newton step
(``λ = 0``, an infinite radius until a step has failed) is tried, and taken
unchanged whenever it lowers the cost; damping starts only after it fails.  So
a calibration whose Gauss-Newton steps all lowered the cost has exactly the
iterates it had without step control.  A step is accepted when the cost does
not rise (``ρ ≥ 0``, ``ρ`` the ratio of the actual to the predicted decrease);
``ρ`` adapts the damping (Nielsen's rule for λ, the classical radius rule for
the dogleg).  Convergence is decided on undamped steps only: a damped step is
short by design, so its small change says nothing about the optimum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A rejected undamped step that predicted a decrease below this fraction of the cost was at the optimum ...
ATOP = 1e-8
#: ... or below this fraction of what moving the parameters by one standard error costs
#: (``cost / dof``): the solution is then within a few per cent of a standard error of it.
ATOP_STATISTICAL = 1e-3

STEP_CONTROLS = ("dogleg", "lm")
#: First damping after a failed Gauss-Newton step: this times the largest eigenvalue of ``G``.
LM_TAU = 1e-3
#: The damping limit: λ above this times the largest eigenvalue (the step is then the gradient / λ).
LM_MAX = 1e16
#: First trust radius after a failed Gauss-Newton step: this fraction of its length.
RADIUS_START = 0.25
#: The smallest trust radius, relative to the Gauss-Newton step's length.
RADIUS_MIN = 1e-16
#: Damped trials in one iteration before the damping counts as at its limit.
MAX_TRIALS = 60


# ---------------------------------------------------------------------- steps in rotated coordinates
def lm_step(s, h, keep, lam):
    """``u = -h / (s + λ)`` on ``keep`` (zero elsewhere); ``lam (P,)``, 0 for Gauss-Newton."""
    lam = np.asarray(lam, float)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(keep, -h / (s + lam), 0.0)
    return np.where(np.isfinite(u), u, 0.0)


def gauss_newton_step(s, h, keep):
    """The undamped minimum-norm step ``-h / s`` on ``keep``."""
    return lm_step(s, h, keep, np.zeros(np.shape(s)[:-1]))


def dogleg_step(s, h, keep, radius):
    """The dogleg step within ``radius (P,)``: Gauss-Newton inside it, else from the Cauchy point on."""
    radius = np.asarray(radius, float)
    gn = gauss_newton_step(s, h, keep)
    hk = np.where(keep, h, 0.0)
    g2 = np.einsum("...i,...i->...", hk, hk)
    curv = np.einsum("...i,...i,...i->...", hk, s, hk)
    with np.errstate(divide="ignore", invalid="ignore"):
        cauchy = -(g2 / curv)[..., None] * hk
    cauchy = np.where(np.isfinite(cauchy), cauchy, 0.0)
    n_gn, n_c = _norm(gn), _norm(cauchy)
    # On the segment cauchy + t (gn - cauchy), |.| = radius: the positive root of a quadratic.
    diff = gn - cauchy
    a = np.einsum("...i,...i->...", diff, diff)
    b = 2 * np.einsum("...i,...i->...", cauchy, diff)
    c = n_c**2 - radius**2
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip((-b + np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))) / (2 * a), 0.0, 1.0)
        towards = cauchy + np.where(np.isfinite(t), t, 0.0)[..., None] * diff
        cut = cauchy * (radius / n_c)[..., None]
    inside = (n_gn <= radius)[..., None]
    beyond_cauchy = (n_c >= radius)[..., None]
    out = np.where(inside, gn, np.where(beyond_cauchy, cut, towards))
    return np.where(np.isfinite(out), out, 0.0)


def predicted_decrease(s, h, u):
    """Decrease of ``|F + J δ|²`` that the linear model predicts for the rotated step ``u``."""
    return -(2.0 * np.einsum("...i,...i->...", u, h) + np.einsum("...i,...i,...i->...", u, s, u))


def _norm(u):
    return np.sqrt(np.einsum("...i,...i->...", u, u))


def step_norm(u):
    """Length of a step in scaled coordinates (rotations keep it)."""
    return _norm(u)


# ---------------------------------------------------------------------- acceptance and stopping
def accepted(cost, cost_new):
    """A trial point is taken when its cost is finite and not higher (``ρ ≥ 0``)."""
    cost_new = np.asarray(cost_new, float)
    return np.isfinite(cost_new) & (cost_new <= cost)


def at_optimum(predicted, rss, ftol, floor):
    """Before a step: nothing left to gain (the full step predicts under ``ftol`` of the cost)."""
    return (np.asarray(predicted) <= ftol * np.asarray(rss)) | (np.asarray(rss) <= floor)


def stalled(cost, cost_new, ftol, floor):
    """After an undamped step: the relative change below ``ftol``, or both costs at rounding level.

    (An exact fit, where the relative change of rounding noise is O(1), not small.)
    """
    cost, cost_new = np.asarray(cost, float), np.asarray(cost_new, float)
    return ((np.abs(cost - cost_new) <= ftol * np.maximum(cost_new, 1e-300))
            | (np.maximum(cost, cost_new) <= floor))


def at_top(predicted, cost, dof):
    """A rejected undamped step that could gain at most ``ATOP`` of the cost, or a thousandth of a
    standard error's worth, was at the optimum: the Gauss-Newton model is exact only to about that
    where the whitening depends on ``d`` (implicit constraints) or the poses are re-solved."""
    dof = np.maximum(np.asarray(dof), 1)
    return np.asarray(predicted) <= np.maximum(ATOP, ATOP_STATISTICAL / dof) * np.asarray(cost)


def small_step(norm, d_norm, xtol):
    """The scaled step below ``xtol`` relative to the scaled parameters."""
    return np.asarray(norm) <= xtol * (np.asarray(d_norm) + xtol)


# ---------------------------------------------------------------------- the damping
@dataclass
class Damping:
    """The damping of ``P`` solves: λ (Levenberg-Marquardt) or the trust radius (dogleg).

    ``value`` 0 (λ) or inf (radius) means undamped: the state every solve
    starts in, and stays in while its Gauss-Newton steps lower the cost.
    """

    kind: str
    value: np.ndarray
    nu: np.ndarray

    @classmethod
    def start(cls, kind: str, P: int = 1) -> "Damping":
        if kind not in STEP_CONTROLS:
            raise ValueError(f"step control must be one of {STEP_CONTROLS}, got {kind!r}")
        undamped = 0.0 if kind == "lm" else np.inf
        return cls(kind, np.full(P, undamped), np.full(P, 2.0))

    def take(self, rows) -> "Damping":
        return Damping(self.kind, self.value[rows].copy(), self.nu[rows].copy())

    def put(self, rows, other: "Damping") -> None:
        self.value[rows], self.nu[rows] = other.value, other.nu

    def undamped_first(self, s, h, keep):
        """Whether the first step tried in an iteration is Gauss-Newton's ``(B,)``: always with λ,
        unless the trust radius excludes it with dogleg."""
        if self.kind == "lm" or np.isposinf(self.value).all():    # (no radius yet: any finite step)
            return np.ones(len(s), bool)
        return _norm(gauss_newton_step(s, h, keep)) <= self.value

    def engage(self, s, h, keep) -> None:
        """Damp where the undamped step failed: the remembered damping, or a first one."""
        if self.kind == "lm":
            first = LM_TAU * np.max(np.where(keep, s, 0.0), axis=-1)
            self.value = np.where(self.value > 0, self.value, first)
        else:
            first = RADIUS_START * _norm(gauss_newton_step(s, h, keep))
            self.value = np.minimum(self.value, first)

    def step(self, s, h, keep):
        """The damped step of the current damping."""
        if self.kind == "lm":
            return lm_step(s, h, keep, self.value)
        return dogleg_step(s, h, keep, self.value)

    def update(self, ok, rho, norm) -> None:
        """After a damped trial: Nielsen's rule (λ), or the radius rule (dogleg)."""
        rho = np.where(np.isfinite(rho), rho, -np.inf)
        if self.kind == "lm":
            shrink = np.maximum(1.0 / 3.0, 1.0 - (2.0 * np.clip(rho, 0, 1) - 1.0) ** 3)
            self.value = np.where(ok, self.value * shrink, self.value * self.nu)
            self.nu = np.where(ok, 2.0, self.nu * 2.0)
        else:
            r = self.value
            r = np.where(rho < 0.25, 0.25 * np.minimum(r, norm), r)
            r = np.where(ok & (rho > 0.75) & (norm >= 0.99 * self.value), 2.0 * self.value, r)
            self.value = r

    def at_limit(self, s, h, keep) -> np.ndarray:
        """Where the damping cannot grow further: λ beyond ``LM_MAX`` of the largest eigenvalue, or
        a radius below ``RADIUS_MIN`` of the Gauss-Newton step."""
        if self.kind == "lm":
            return self.value > LM_MAX * np.max(np.where(keep, s, 0.0), axis=-1)
        return self.value < RADIUS_MIN * _norm(gauss_newton_step(s, h, keep))


__all__ = ["STEP_CONTROLS", "Damping", "lm_step", "dogleg_step", "gauss_newton_step", "predicted_decrease",
           "accepted", "at_optimum", "stalled", "at_top", "small_step", "step_norm", "ATOP",
           "ATOP_STATISTICAL", "MAX_TRIALS"]

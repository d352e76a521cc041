"""Batched Monte Carlo: many noise draws of one calibration, one vectorised Gauss-Newton over the draws.

The draws are the data's model-consistent version (the outputs the truth
``d_true`` gives at the measured inputs) plus fresh Gaussian noise of the
stated sigma on every measured channel (outputs; inputs whose sigma is not
zero).  Draw ``k`` is seeded by ``SeedSequence(seed, spawn_key=(k,))``, the
``k``-th child of ``SeedSequence(seed).spawn``: the same seed gives the same
draws, whatever the number of draws or the chunking.

Every draw is calibrated by the single solver's rules, all draws of a chunk
at once (:mod:`mechcal.core.batch_gauss_newton` says how, and why the
normal-matrix route is accurate enough); each draw reports its own standard
errors ``s² (JᵀJ)⁻¹``, so the coverage of the reported 95 % intervals is a
test of the uncertainty :func:`mechcal.calibrate` reports.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import DomainError, UserError
from .batch_gauss_newton import FAILED, BatchGaussNewton, BatchSolution
from .calibrate import solve
from .data import Measurements, missing_outputs
from .parameters import sigma_in_mechanism_units
from .problem import make_problem
from .result import Result
from .solver import SolverOptions

__all__ = ["monte_carlo", "MonteCarlo", "Draws", "MAX_DRAWS", "Z95", "FAILED"]

#: Bound on the number of draws (what a user's number can make us compute).
MAX_DRAWS = 100_000
#: Memory of one chunk's whitened ``[J | F]`` (draws per chunk by default: this / its size per draw).
CHUNK_BYTES = 32 * 2**20
#: Two-sided 95 % quantile of the normal distribution (the reported intervals: ± Z95 se).
Z95 = 1.959963984540054


@dataclass(frozen=True, eq=False)
class Draws:
    """The noise draws: the noise-free data and the seeded noise of every draw (mechanism units).

    Attributes
    ----------
    data : Measurements
        The given data (its inputs are the noise-free inputs).
    V : ndarray (n, q)
        Noise-free outputs: those of ``d_true`` at the measured inputs.
    sigma_v, sigma_s : ndarray (q,), (r,)
        Standard deviations of the outputs' and inputs' noise (0: none).
    seed : int
    """

    data: Measurements
    V: np.ndarray
    sigma_v: np.ndarray
    sigma_s: np.ndarray
    seed: int

    def noise(self, ks):
        """``(dV (P, n, q), dS (P, n, r) or None)`` of draws ``ks``: each from its own seed."""
        n, q, r = self.V.shape[0], self.V.shape[1], self.data.S.shape[1]
        inputs = bool(self.sigma_s.any())
        dV = np.empty((len(ks), n, q))
        dS = np.empty((len(ks), n, r)) if inputs else None
        for j, k in enumerate(ks):
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(self.seed, spawn_key=(int(k),))))
            dV[j] = rng.standard_normal((n, q))
            if inputs:
                dS[j] = rng.standard_normal((n, r))
        return dV * self.sigma_v, (None if dS is None else dS * self.sigma_s)

    def measurements(self, k: int) -> Measurements:
        """Draw ``k`` as a data set (what :func:`mechcal.calibrate` of that draw is given)."""
        dV, dS = self.noise([k])
        S = self.data.S if dS is None else self.data.S + dS[0]
        return dataclasses.replace(self.data, S=S, V=self.V + dV[0], source=f"{self.data.source} (draw {k})",
                                   sha256=f"{self.data.sha256}:{self.seed}:{k}")


@dataclass(frozen=True, eq=False)
class MonteCarlo:
    """What :func:`monte_carlo` found.

    Attributes
    ----------
    reference : Result
        The plain calibration of the given data (its free parameters are the draws').
    d_true : ndarray (p,)
        The truth the draws were simulated with; ``truth`` says where it came from
        (``"given"`` or ``"reference"``: the reference solution).
    d, std_error : ndarray (draws, p)
        Each draw's solution and its own standard errors ``s² (JᵀJ)⁻¹`` (0 for
        fixed parameters, NaN where not identifiable or where the draw failed).
    status : ndarray of int (draws,)
        :class:`mechcal.core.solver.Status` of each draw, or ``FAILED``.
    n_iterations, rank : ndarray of int (draws,)
    sigma_hat : ndarray (draws,)
        Residual standard deviation of each draw (whitened units).
    draws : Draws
    """

    reference: Result
    d_true: np.ndarray
    truth: str
    d: np.ndarray
    std_error: np.ndarray
    status: np.ndarray
    n_iterations: np.ndarray
    rank: np.ndarray
    sigma_hat: np.ndarray
    draws: Draws

    @property
    def solved(self) -> np.ndarray:
        """Draws with a solution (every status but ``FAILED``)."""
        return self.status != FAILED

    @property
    def rank_deficient(self) -> np.ndarray:
        """Draws whose rank is below the reference's (the single calibration's)."""
        return self.solved & (self.rank < self.reference.rank)

    def summary(self) -> dict:
        """Per parameter ``(p,)``: mean, spread (std), bias vs ``d_true``, mean reported
        standard error and coverage of the 95 % intervals ``|d - d_true| <= Z95 se``."""
        d, se = self.d[self.solved], self.std_error[self.solved]
        with np.errstate(invalid="ignore", divide="ignore"):     # no draw with a standard error: NaN
            known = np.isfinite(se)
            inside = np.abs(d - self.d_true) <= Z95 * se
            coverage = (inside & known).sum(axis=0) / known.sum(axis=0)
            mean_se = np.where(known, se, 0.0).sum(axis=0) / known.sum(axis=0)
        nan = np.full(self.d_true.size, np.nan)
        mean = d.mean(axis=0) if len(d) else nan
        return {"mean": mean, "spread": d.std(axis=0, ddof=1) if len(d) > 1 else nan,
                "bias": mean - self.d_true, "mean_std_error": mean_se,
                "coverage": np.where(self.reference.free, coverage, np.nan)}


def monte_carlo(mechanism, data: Measurements, draws: int = 1000, *, sigma=None, seed: int = 0, free=None,
                fixed=None, d0=None, d_true=None, options: SolverOptions | None = None,
                chunk_size: int | None = None) -> MonteCarlo:
    """Calibrate ``draws`` noisy copies of ``data`` at once (the solver's options checked by the caller).

    Parameters
    ----------
    mechanism : Mechanism
    data : Measurements
        The data; its inputs and the truth give the noise-free data (self-calibration data refused).
    draws : int
        1 to ``MAX_DRAWS``.
    sigma : dict
        Standard deviation of every measured output (and of uncertain inputs), in the data's
        units: the draws' noise and the calibrations' weights.
    seed : int
        Seeds draw ``k`` by ``SeedSequence(seed, spawn_key=(k,))``.
    free, fixed, d0
        As for :func:`mechcal.calibrate` (the draws calibrate the reference's free parameters).
    d_true : array_like (p,), optional
        The truth to simulate with; default the reference solution.
    options : SolverOptions
    chunk_size : int, optional
        Draws solved at once (memory is proportional to it); default ``CHUNK_BYTES`` of whitened
        ``[J | F]``.  The results do not depend on it.
    """
    if not isinstance(data, Measurements):
        raise TypeError("data: expected Measurements (see mechcal.read_measurements)")
    options = SolverOptions() if options is None else options
    if not _whole(draws, 1, MAX_DRAWS):
        raise UserError(f"expected a whole number of draws from 1 to {MAX_DRAWS}, got {draws!r}", key="draws")
    if not _whole(seed, 0, None):
        raise UserError(f"expected a whole number >= 0, got {seed!r}", key="seed")
    if chunk_size is not None and not _whole(chunk_size, 1, MAX_DRAWS):
        raise UserError(f"expected a whole number of draws from 1 to {MAX_DRAWS}, got {chunk_size!r}",
                        key="chunk_size")
    if data.self_calibration:
        raise UserError("self-calibration data (unmeasured outputs) are not supported by the Monte Carlo yet",
                        data.source, key="data")
    if missing_outputs(mechanism, data) is not None:
        raise UserError("lost marker readings (empty cells) are not supported by the Monte Carlo yet: give "
                        "it the poses with every marker measured", data.source, key="data")
    if not sigma:
        raise UserError("the noise level of every measured channel is needed (e.g. {'xV': 0.002, ...}, "
                        "in the data's units)", key="sigma")
    sigma_mech = sigma_in_mechanism_units(mechanism, sigma, data)
    missing = [n for n in mechanism.output_names if n not in sigma_mech]
    if missing:
        raise UserError(f"no standard deviation for the output(s) {', '.join(missing)}: the draws need "
                        f"the noise of every measured output", key="sigma")
    reference = solve(mechanism, data, free=free, fixed=fixed, sigma=sigma, d0=d0, options=options)
    truth = "reference" if d_true is None else "given"
    d_true = reference.d.copy() if d_true is None else np.asarray(d_true, dtype=float).copy()
    if d_true.shape != reference.d.shape or not np.isfinite(d_true).all():
        raise UserError(f"expected {reference.d.size} finite values", key="d_true")
    sv = np.array([sigma_mech.get(n, 0.0) for n in mechanism.output_names])
    ss = np.array([sigma_mech.get(n, 0.0) for n in mechanism.input_names])
    plan = Draws(data, _noise_free_outputs(mechanism, data, d_true), sv, ss, int(seed))
    problem = make_problem(mechanism, data, reference.free, sigma, options.chunk_size)
    # Every draw starts where the reference calibration started (the design, its frames, or d0).
    solver = BatchGaussNewton(problem, plan.V, options, reference.d_start, reference.structure)
    n_chunk = int(chunk_size or max(1, CHUNK_BYTES // (8 * problem.n_equations * (solver.pf + 1))))
    out = [solver.solve(*plan.noise(range(a, min(a + n_chunk, draws)))) for a in range(0, draws, n_chunk)]
    fields = [np.concatenate([getattr(x, f.name) for x in out]) for f in dataclasses.fields(BatchSolution)]
    return MonteCarlo(reference, d_true, truth, *fields, plan)


def _whole(value, low, high) -> bool:
    """Whether ``value`` is an integer (not a bool) from ``low`` to ``high`` (None: unbounded)."""
    return (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= low
            and (high is None or value <= high))


def _noise_free_outputs(mechanism, data, d_true):
    """The outputs ``d_true`` gives at the measured inputs (explicit: measured minus residual)."""
    try:
        if mechanism.explicit:
            return data.V - mechanism.f(d_true, data.S, data.V)
        if mechanism.shape["m"] != mechanism.shape["q"]:
            raise UserError(f"{mechanism.name} has {mechanism.shape['m']} constraints for "
                            f"{mechanism.shape['q']} outputs: the noise-free outputs are not defined by the "
                            f"inputs (the Monte Carlo needs explicit mechanisms or as many constraints as "
                            f"outputs)", key="data")
        return np.asarray(mechanism.forward(d_true, data.S, V0=data.V), dtype=float)
    except DomainError as exc:
        raise UserError(f"the truth puts poses outside the model's domain: {exc}", data.source,
                        key="d_true") from None

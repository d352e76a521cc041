"""The batched Monte Carlo as an ``xarray.Dataset`` (the engine is :mod:`mechcal.core.montecarlo`).

:func:`monte_carlo` checks its keywords with the settings models of
:func:`mechcal.calibrate` (a value is refused with the same words), calibrates
``draws`` noisy copies of the data at once and returns the draws' solutions,
the reference solution and the summary per parameter (docs/design.md,
"Batched Monte Carlo").
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np

from .._version import __version__
from ..core import montecarlo as _mc
from ..core.data import combine
from ..core.solver import SolverOptions, Status
from ..io.models import check_keywords
from ..stages.calibration.settings import Parameters, Solver, Weights

if TYPE_CHECKING:
    import xarray

__all__ = ["monte_carlo", "dataset_of"]

_S = SolverOptions()
_PER_PARAMETER = "per parameter: see variable 'unit'"

#: ``status(draw)`` codes in words (the dataset's attribute ``status_codes`` says the same).
STATUS_TEXT = {_mc.FAILED: "failed: the steps left the model's domain",
               **{int(s): s.message for s in Status}}


def monte_carlo(mechanism, data, draws: int = 1000, *, sigma=None, seed: int = 0, free=None, fixed=None,
                d0=None, d_true=None, max_iterations: int = _S.max_iterations, ftol: float = _S.ftol,
                xtol: float = _S.xtol, rcond: float = _S.rcond, scaling: str = _S.scaling,
                loss: str = _S.loss, loss_scale=_S.loss_scale, step_control: str = _S.step_control,
                initial: str = _S.initial, chunk_size: int | None = None) -> "xarray.Dataset":
    """Calibrate ``draws`` noise draws of ``data`` in one vectorised Gauss-Newton over the draws.

    The draws are the data's model-consistent version (the outputs of
    ``d_true`` at the measured inputs) plus fresh Gaussian noise of ``sigma``
    on every measured channel; each is calibrated as :func:`mechcal.calibrate`
    would calibrate it, with its own standard errors.

    Parameters
    ----------
    mechanism : Mechanism
    data : Measurements or list of Measurements
        Externally measured data (self-calibration data are refused for now).
    draws : int
        Number of noise draws, 1 to ``mechcal.core.montecarlo.MAX_DRAWS`` (100,000).
    sigma : dict
        Standard deviation of every output (and of any uncertain input), in the
        data's units: the noise of the draws and the weights of their fits.
    seed : int
        Draw ``k`` is seeded by ``numpy.random.SeedSequence(seed, spawn_key=(k,))``: the
        same seed gives the same draws, whatever ``draws`` and ``chunk_size``.
    free, fixed, d0
        As for :func:`mechcal.calibrate`; the draws calibrate the parameters the
        reference calibration freed.
    d_true : array_like (p,), optional
        The truth the draws are simulated with (the mechanism's units); default
        the reference solution.
    max_iterations, ftol, xtol, rcond, scaling, loss, loss_scale, step_control, initial
        The solver's settings, as for :func:`mechcal.calibrate`: every draw is
        solved by the same rules (a robust loss's reweighted passes with the
        draw's own scale, damped steps where the undamped one fails), from the
        reference calibration's start.
    chunk_size : int, optional
        Draws solved at once (memory is proportional to it); the results do not depend on it.

    Returns
    -------
    xarray.Dataset
        ``d(draw, parameter)``, ``std_error(draw, parameter)``, ``status``,
        ``n_iterations``, ``rank``, ``rank_deficient``, ``sigma_hat`` per draw;
        ``d_reference``, ``std_error_reference``, ``d_true`` and the summary
        ``mean``, ``spread``, ``bias``, ``mean_std_error``, ``coverage`` per
        parameter (see :func:`dataset_of`).

    Raises
    ------
    UserError
        Bad arguments: draws out of range, unknown parameter or channel names,
        sigma missing for an output, self-calibration data, a bad solver setting.
    """
    params = check_keywords(Parameters, free="all" if free is None else (list(free) if isinstance(
        free, tuple) else free), fixed=list(fixed or []))
    if sigma is not None:
        check_keywords(Weights, sigma=sigma)
    solver = check_keywords(Solver, max_iterations=max_iterations, ftol=ftol, xtol=xtol, rcond=rcond,
                            scaling=scaling, loss=loss, loss_scale=loss_scale, step_control=step_control,
                            initial=initial)
    if isinstance(data, (list, tuple)):
        data = combine(data)
    mc = _mc.monte_carlo(mechanism, data, draws, sigma=sigma, seed=seed, free=params.free,
                         fixed=params.fixed, d0=d0, d_true=d_true, options=solver.options(),
                         chunk_size=chunk_size)
    return dataset_of(mc, mechanism, sigma)


def dataset_of(mc: _mc.MonteCarlo, mechanism, sigma) -> "xarray.Dataset":
    """The dataset of a :class:`mechcal.core.montecarlo.MonteCarlo` (names: a public contract).

    Variables per draw and parameter: ``d`` and ``std_error`` (the draw's own
    ``s² (JᵀJ)⁻¹``; 0 fixed, NaN not identifiable or failed).  Per draw:
    ``status`` (codes in the attribute ``status_codes``), ``n_iterations``,
    ``rank``, ``rank_deficient`` (1 where the rank is below the reference's),
    ``sigma_hat``.  Per parameter: ``d_true`` (the truth simulated with),
    ``d_reference`` and ``std_error_reference`` (the plain calibration of the
    given data), ``d_nominal`` (the design), ``d_start`` (where every draw started:
    the reference's start), ``calibrated``, ``unit`` and the
    summary over the solved draws: ``mean``, ``spread`` (standard deviation),
    ``bias`` (``mean - d_true``), ``mean_std_error``, ``coverage`` (fraction of
    draws with ``|d - d_true| <= 1.96 std_error``).
    """
    import xarray as xr  # here, not at import: ``import mechcal`` stays light

    ref = mc.reference
    names = list(ref.parameter_names)
    units = list(ref.parameter_units)
    summary = mc.summary()
    par, per_draw = ("parameter",), ("draw",)
    both = ("draw", "parameter")
    with np.errstate(invalid="ignore"):
        coverage_mean = float(np.nanmean(summary["coverage"])) if ref.free.any() else float("nan")
    variables = {
        "d": (both, mc.d, {"long_name": "each draw's solution", "units": _PER_PARAMETER}),
        "std_error": (both, mc.std_error, {"long_name": "each draw's own standard error, from s^2 (J^T J)^-1",
                                           "units": _PER_PARAMETER}),
        "status": (per_draw, mc.status.astype(np.int8), {"long_name": "why the draw's iterations stopped"}),
        "n_iterations": (per_draw, mc.n_iterations.astype(np.int32)),
        "rank": (per_draw, mc.rank.astype(np.int32)),
        "rank_deficient": (per_draw, mc.rank_deficient.astype(np.int8),
                           {"long_name": "1 where the draw's rank is below the reference calibration's"}),
        "sigma_hat": (per_draw, mc.sigma_hat, {"long_name": "residual standard deviation (whitened)"}),
        "d_true": (par, mc.d_true, {"long_name": f"the truth the draws were simulated with ({mc.truth})"}),
        "d_reference": (par, ref.d, {"long_name": "the plain calibration of the given data"}),
        "std_error_reference": (par, ref.std_error),
        "d_nominal": (par, ref.d_nominal, {"long_name": "design values"}),
        "d_start": (par, ref.d_start, {"long_name": "start values of every draw (the reference's)",
                                       "initial": ref.start.initial if ref.start is not None else "given"}),
        "calibrated": (par, ref.free.astype(np.int8)),
        "unit": (par, np.array(units, dtype=object)),
        "mean": (par, summary["mean"]),
        "spread": (par, summary["spread"], {"long_name": "standard deviation over the draws"}),
        "bias": (par, summary["bias"], {"long_name": "mean - d_true"}),
        "mean_std_error": (par, summary["mean_std_error"]),
        "coverage": (par, summary["coverage"],
                     {"long_name": "fraction of draws with |d - d_true| <= 1.96 std_error"}),
    }
    attrs = {
        "mechanism": ref.mechanism, "mechcal_version": __version__, "draws": int(len(mc.d)),
        "seed": int(mc.draws.seed), "sigma": json.dumps(dict(sigma or {})),
        "sigma_units": f"length={mc.draws.data.length_unit}, angle={mc.draws.data.angle_unit}",
        "truth": mc.truth, "confidence": 0.95, "z": _mc.Z95, "coverage_mean": coverage_mean,
        "solved": int(mc.solved.sum()), "rank_deficient_draws": int(mc.rank_deficient.sum()),
        "reference_rank": int(ref.rank),
        "status_codes": json.dumps({str(k): v for k, v in STATUS_TEXT.items()}),
        "data_source": mc.draws.data.source, "data_sha256": mc.draws.data.sha256,
    }
    ds = xr.Dataset({k: xr.Variable(*v) for k, v in variables.items()},
                    coords={"draw": np.arange(len(mc.d)), "parameter": names}, attrs=attrs)
    for name in ("d_true", "d_reference", "std_error_reference", "d_nominal", "d_start", "mean", "spread",
                 "bias",
                 "mean_std_error"):
        ds[name].attrs["units"] = _PER_PARAMETER
    return ds

"""``calibrate``: argument checks, the Gauss-Newton solve, and the result."""

from __future__ import annotations

import warnings

import numpy as np

from ..errors import RankDeficiencyWarning, UserError
from . import units as _units
from .data import Measurements, check_gross_errors, report_factors
from .problem import CalibrationProblem
from .result import Result, ValidationResult
from .solver import gauss_newton
from .uncertainty import analyse

SCALINGS = ("columns", "none")


def resolve_free(mechanism, free=None, fixed=None) -> np.ndarray:
    """Boolean mask of the free parameters from names to free and/or to fix."""
    names = list(mechanism.parameter_names)
    if isinstance(free, str):
        if free != "all":
            raise UserError(f"free: expected 'all' or a list of parameter names, got {free!r}")
        free = None
    mask = np.ones(len(names), bool) if free is None else np.zeros(len(names), bool)
    for label, group, value in (("free", free, True), ("fixed", fixed, False)):
        for n in group or ():
            if n not in names:
                from difflib import get_close_matches

                close = get_close_matches(str(n), names, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise UserError(f"{label}: unknown parameter {n!r}{hint}; "
                                f"{mechanism.name} has {', '.join(names)}")
            mask[names.index(n)] = value
    if not mask.any():
        raise UserError("no parameter is free to calibrate")
    return mask


def calibrate(mechanism, data: Measurements, *, free=None, fixed=None, sigma=None, d0=None,
              max_iterations: int = 20, ftol: float = 1e-10, xtol: float = 1e-10,
              rcond: float = 1e-10, scaling: str = "columns", chunk_size: int = 50_000,
              outlier_factor: float = 100.0, validation: Measurements | None = None,
              provenance=None) -> Result:
    """Calibrate ``mechanism`` on ``data`` by Gauss-Newton with the SVD.

    Parameters
    ----------
    mechanism : Mechanism
        The mechanism, with its nominal design (the start values unless ``d0``).
    data : Measurements
        Calibration measurements (see :func:`mechcal.read_measurements`).
    free : 'all', 'identifiable' or list of str, optional
        Parameters to calibrate (default all).  ``'identifiable'``: a maximal
        identifiable subset of all parameters (less ``fixed``), chosen by QR
        with column pivoting on the scaled Jacobian at the start values; the
        others are fixed and ``Result.identifiability`` says why.
    fixed : list of str, optional
        Parameters to keep at their start values.
    sigma : dict, optional
        Standard deviation of each measured channel, in the data's units.
    d0 : array_like (p,), optional
        Start values (default: the nominal design).
    max_iterations : int
        Iteration limit (>= 1).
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
        A pose whose residual at the start values exceeds this many times the
        median pose residual is a gross error (raised, naming the poses);
        0 disables the check.
    validation : Measurements, optional
        Held-out poses: residuals before and after are reported.
    provenance : dict, optional
        Extra provenance (pipeline hash) recorded in the result.

    Returns
    -------
    Result

    Raises
    ------
    UserError
        Bad arguments, too few poses, or poses outside the model's domain.
    """
    if not isinstance(data, Measurements):
        raise TypeError("data: expected Measurements (see mechcal.read_measurements)")
    _check_int("max_iterations", max_iterations, 1)
    for label, v in (("ftol", ftol), ("xtol", xtol), ("rcond", rcond)):
        if not (_is_number(v) and 0 <= v < 1):
            raise UserError(f"{label}: must be a number in [0, 1), got {v!r}")
    if scaling not in SCALINGS:
        raise UserError(f"scaling: must be one of {', '.join(SCALINGS)}, got {scaling!r}")
    _check_int("chunk_size", chunk_size, 1)
    if not (_is_number(outlier_factor) and outlier_factor >= 0):
        raise UserError(f"outlier_factor: must be a number >= 0, got {outlier_factor!r}")
    d_start = mechanism.nominal.copy() if d0 is None else np.asarray(d0, dtype=float).copy()
    if d_start.shape != mechanism.nominal.shape or not np.isfinite(d_start).all():
        raise UserError(f"d0: expected {mechanism.nominal.size} finite values")
    identifiability = None
    if isinstance(free, str) and free == "identifiable":
        from .identifiability import identifiable_subset

        try:
            identifiability = identifiable_subset(mechanism, data, None, fixed=fixed, d=d_start,
                                                  rcond=rcond, sigma=sigma, chunk_size=chunk_size)
        except UserError as exc:
            raise exc.located(data.source) from None
        mask = identifiability.kept
    else:
        mask = resolve_free(mechanism, free, fixed)
    pf = int(mask.sum())
    m = mechanism.shape["m"]
    if data.n * m <= pf:
        raise UserError(f"{data.n} poses give {data.n * m} equations, but {pf} parameters are free: "
                        f"need more than {pf} equations", data.source)
    sigma_mech = sigma_in_mechanism_units(mechanism, sigma, data)

    problem = CalibrationProblem(mechanism, data, mask, sigma_mech, chunk_size)
    try:
        lin0 = problem.linearize(d_start)
        check_gross_errors(problem.residuals(d_start), data, outlier_factor, data.length_unit)
        history, status, nfev = gauss_newton(problem, d_start, max_iterations=max_iterations,
                                             ftol=ftol, xtol=xtol, rcond=rcond, scaling=scaling,
                                             lin0=lin0)
    except UserError as exc:
        raise exc.located(data.source) from None
    return make_result(mechanism, problem, history, status, nfev, d_start, validation, provenance,
                       identifiability=identifiability)


def make_result(mechanism, problem, history, status, nfev, d_start, validation=None,
                provenance=None, extra=None, identifiability=None) -> Result:
    """Assemble a :class:`Result` from a finished iteration history."""
    data, mask = problem.data, problem.free
    last = history[-1]
    names = mechanism.parameter_names
    if last.svd.rank < int(mask.sum()):
        unc = analyse(last.svd, last.lin.rss, problem.n_equations, mask, names)
        warnings.warn(
            f"rank deficient: rank {last.svd.rank} of {int(mask.sum())} free parameters; "
            f"not determined by the data: {'; '.join(nd.text for nd in unc.null_space)}. "
            f"The minimum-norm change from the start values (in the solver's scaled "
            f"coordinates) is returned.",
            RankDeficiencyWarning, stacklevel=3)
    val = None
    if validation is not None:
        fac = report_factors(mechanism.constraint_kinds, mechanism,
                             validation.length_unit, validation.angle_unit)
        try:
            r_after = mechanism.f(last.d, validation.S, validation.V) * fac
            r_before = mechanism.f(d_start, validation.S, validation.V) * fac
        except UserError as exc:
            raise exc.located(validation.source) from None
        val = ValidationResult(r_after, r_before, validation.pose, validation.source, validation.sha256)
    from .. import __version__

    prov = {"mechcal_version": __version__, "data_source": data.source, "data_sha256": data.sha256}
    if validation is not None:
        prov.update(validation_source=validation.source, validation_sha256=validation.sha256)
    prov.update(provenance or {})
    return Result(
        mechanism=mechanism.name, parameter_names=names, parameter_units=mechanism.parameter_units,
        parameter_kinds=mechanism.parameter_kinds,
        free=mask, d_nominal=d_start, d=last.d, history=history, status=status, nfev=nfev,
        rank=last.svd.rank, residual=problem.residuals(last.d), pose=data.pose,
        constraint_names=mechanism.constraint_names,
        constraint_kinds=mechanism.constraint_kinds, length_unit=data.length_unit,
        angle_unit=data.angle_unit, weighted=problem.sigma is not None,
        identifiability=identifiability, validation=val,
        provenance=prov, extra=dict(extra or {}))


def sigma_in_mechanism_units(mechanism, sigma, data):
    """``sigma`` per channel in the data's units -> the mechanism's units (checked)."""
    if sigma is None:
        return None
    if not isinstance(sigma, dict):
        raise UserError("sigma: expected a mapping of channel name to standard deviation")
    kinds = dict(zip(mechanism.input_names + mechanism.output_names,
                     mechanism.input_kinds + mechanism.output_kinds))
    out = {}
    for name, value in sigma.items():
        if name not in kinds:
            raise UserError(f"sigma: unknown channel {name!r} (channels: {', '.join(kinds)})")
        if not (_is_number(value) and np.isfinite(value) and value >= 0):
            raise UserError(f"sigma.{name}: must be a finite number >= 0, got {value!r}")
        unit_from = data.length_unit if kinds[name] == "length" else data.angle_unit
        unit_to = mechanism.length_unit if kinds[name] == "length" else mechanism.angle_unit
        out[name] = float(value) * _units.factor(unit_from, unit_to)
    return out


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _check_int(label, v, minimum):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
        raise UserError(f"{label}: must be an integer >= {minimum}, got {v!r}")

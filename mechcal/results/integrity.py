"""What :func:`mechcal.load_results` checks before results are used: the model, the arrays, the covariance.

Nothing a file lacks or adds skips a check: the calibration poses and their
residuals are required (format 1 always writes them; self-calibration
included, where ``calibration_outputs`` holds the estimated outputs), and the
rebuilt model must reproduce the residuals there.  The identified values must
be finite numbers of the right shape, and the covariance, which the predicted
errors of ``mechcal command`` come from, a floating-point matrix that is
symmetric, positive semi-definite, finite for every parameter with a standard
error and whose diagonal is the square of ``std_error``.  Every refusal is a
one-line :class:`~mechcal.errors.UserError` naming the file and the variable.
"""

from __future__ import annotations

import numpy as np

from ..core import units as _units
from ..core.data import marker_groups
from ..errors import UserError

#: The stored residuals must be reproduced to this, relative to the size of the outputs.
MODEL_TOLERANCE = 1e-9
#: Relative tolerance of the covariance's symmetry, of its diagonal against std_error² and of its
#: smallest eigenvalue (rounding of a matrix written as float64 is far below).
COVARIANCE_TOLERANCE = 1e-6
#: The variables a results file must have for its model to be checked.
POSE_VARIABLES = ("calibration_inputs", "calibration_outputs", "residual")


def _float_array(stored, name, shape, where, finite=True) -> np.ndarray:
    value = stored[name]
    if value.dtype.kind != "f":
        raise UserError(f"variable {name!r} holds {value.dtype} values, not floating-point numbers "
                        f"(damaged or edited)", where)
    if tuple(value.shape) != tuple(shape):
        raise UserError(f"variable {name!r} has the shape {tuple(value.shape)}, not {tuple(shape)} "
                        f"(damaged or edited)", where)
    if finite and not np.isfinite(value).all():
        raise UserError(f"variable {name!r} is not finite (damaged or edited)", where)
    return np.asarray(value, float)


def check_values(stored, p: int, where: str) -> None:
    """``d``, ``d_nominal``, ``std_error`` and ``covariance`` of ``p`` parameters (see the module)."""
    _float_array(stored, "d", (p,), where)
    _float_array(stored, "d_nominal", (p,), where)
    se = _float_array(stored, "std_error", (p,), where, finite=False)
    if (se[np.isfinite(se)] < 0).any() or np.isinf(se).any():
        raise UserError("variable 'std_error' has negative or infinite values (damaged or edited)", where)
    calibrated = stored["calibrated"]
    if calibrated.dtype.kind not in "iub" or calibrated.shape != (p,) or \
            not np.isin(calibrated, (0, 1)).all():
        raise UserError("variable 'calibrated' is not 0 or 1 per parameter (damaged or edited)", where)
    for name in ("std_error_note", "unit"):
        if stored[name].shape != (p,):
            raise UserError(f"variable {name!r} does not have one entry per parameter (damaged or edited)",
                            where)
    C = _float_array(stored, "covariance", (p, p), where, finite=False)
    known = np.isfinite(se)
    block = C[np.ix_(known, known)]
    if not np.isfinite(block).all():
        raise UserError("variable 'covariance' is not finite where the parameters have standard errors "
                        "(damaged or edited)", where)
    if not block.size:
        return
    scale = max(float(np.abs(block).max()), np.finfo(float).tiny)
    if not np.allclose(block, block.T, rtol=COVARIANCE_TOLERANCE, atol=COVARIANCE_TOLERANCE * scale):
        raise UserError("variable 'covariance' is not symmetric (damaged or edited)", where)
    diag = np.diag(block)
    if not np.allclose(np.sqrt(np.maximum(diag, 0.0)), se[known], rtol=COVARIANCE_TOLERANCE,
                       atol=COVARIANCE_TOLERANCE * np.sqrt(scale)):
        raise UserError("the diagonal of 'covariance' is not the square of 'std_error' (damaged or "
                        "edited)", where)
    lowest = float(np.linalg.eigvalsh((block + block.T) / 2).min())
    if lowest < -COVARIANCE_TOLERANCE * scale:
        raise UserError(f"variable 'covariance' is not positive semi-definite (an eigenvalue "
                        f"{lowest:.3g}; damaged or edited)", where)


def check_model(stored, mechanism, d, where) -> None:
    """The rebuilt model must reproduce the stored residuals at the calibration poses."""
    missing = [n for n in POSE_VARIABLES if n not in stored]
    if missing:
        raise UserError(f"results.nc has no variable {missing[0]!r}: the model cannot be checked against "
                        f"the calibration poses (damaged or edited)", where)
    S = stored["calibration_inputs"]
    n = S.shape[0] if S.ndim == 2 else -1
    S = _float_array(stored, "calibration_inputs", (n, len(mechanism.input_names)), where)
    V = _float_array(stored, "calibration_outputs", (n, len(mechanism.output_names)), where, finite=False)
    residual = _float_array(stored, "residual", (n, len(mechanism.constraint_names)), where, finite=False)
    attrs = stored.attrs
    data_unit = {"length": attrs.get("length_unit", mechanism.length_unit),
                 "angle": attrs.get("angle_unit", mechanism.angle_unit)}
    try:
        fac = np.array([_units.factor(u, data_unit[k]) for k, u in
                        zip(mechanism.constraint_kinds, mechanism.units_of(mechanism.constraint_kinds))])
    except UserError as exc:
        raise UserError(f"records units that are not mechcal's ({exc.bare_message})", where) from None
    lost = _lost_markers(mechanism, V, residual)
    with np.errstate(all="ignore"):
        f, _ = mechanism.evaluate_f(d, S, np.where(lost, 0.0, V))
    diff = np.abs(np.asarray(f) * fac - residual)
    diff[lost] = 0.0
    scale = 1.0 + float(np.nanmax(np.abs(V), initial=0.0))
    worst = float(np.max(diff, initial=0.0)) if np.isfinite(diff).all() else float("inf")
    if worst > MODEL_TOLERANCE * scale:
        raise UserError(f"the mechanism {mechanism.name!r} built here does not reproduce the stored "
                        f"residuals (off by up to {worst:.3g} {data_unit['length']}): its model changed "
                        f"since mechcal {attrs.get('mechcal_version', '?')} wrote these results, or the "
                        f"file was edited", where)


def _lost_markers(mechanism, V, residual) -> np.ndarray:
    """Cells of lost markers: NaN in a marker's columns of an explicit mechanism, their residual stored 0."""
    lost = np.zeros(V.shape, bool)
    if V.shape != residual.shape or tuple(mechanism.constraint_names) != tuple(mechanism.output_names):
        return lost
    for cols in marker_groups(mechanism):
        lost[:, list(cols)] = np.isnan(V[:, list(cols)]) & (residual[:, list(cols)] == 0)
    return lost

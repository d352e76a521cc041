"""What a study records per case: the metrics, what each needs, and how each is computed.

A metric needs one of three things, and a case computes only what its
metrics need:

* ``design``: the nominal design (with the case's overrides) and the
  calibration targets, no simulated machine and no fit: the observability of
  the pose set (:func:`mechcal.core.observability.observability`, on the
  poses the nominal machine takes at the targets);
* ``machine``: the true machine of the case (manufacturing errors from
  ``machine_seed``, unmodelled errors), no fit;
* ``fit``: the calibration, run as ``mechcal run`` runs it (every stage of the
  pipeline), without writing results.

Positioning errors are measured on the validation targets (``simulate.validation``),
simulated on the true machine without noise: the error of a model at a
target is where the machine is minus where the model puts it given the
encoder readings there (``V_true - forward(d, S_read)``); per pose the length
of that vector over the length outputs in µm (the angle outputs apart, in
µrad), then its RMS and max over the poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import units as _units
from ..core.observability import candidates_from_targets, indices_of, observability


@dataclass(frozen=True)
class Metric:
    """One recorded quantity: its name, what it needs, its unit and what it is."""

    name: str
    needs: str           # "design", "machine" or "fit"
    unit: str
    description: str
    per_parameter: bool = False
    text: bool = False


def _m(name, needs, unit, description, **kw):
    return name, Metric(name, needs, unit, description, **kw)


_O = ("geometric mean of the singular values (D-optimality)", "sigma_min / sigma_max", "sigma_min",
      "sigma_min^2 / sigma_max (noise amplification)", "1 / sum(1 / sigma_k)")

#: Every metric a study may ask for, by name (docs/design.md lists them).
METRICS = dict([
    _m("validation_rms", "fit", "um", "RMS over the validation targets of the length of the position "
       "error of the calibrated model on the true machine"),
    _m("validation_max", "fit", "um", "max over the validation targets of the position error's length"),
    _m("validation_angle_rms", "fit", "urad", "the same for the angle outputs (NaN without any)"),
    _m("validation_angle_max", "fit", "urad", "the same, max (NaN without angle outputs)"),
    _m("validation_rms_gauss_newton", "fit", "um", "validation_rms of the plain Gauss-Newton solution "
       "(differs only where a later stage, e.g. subspace, chose another variant)"),
    _m("validation_max_gauss_newton", "fit", "um", "validation_max of the plain Gauss-Newton solution"),
    _m("validation_rms_nominal", "machine", "um", "RMS positioning error of the nominal design on the "
       "true machine (before calibration)"),
    _m("validation_max_nominal", "machine", "um", "max |positioning error| of the nominal design"),
    _m("parameter_error_over_sigma", "fit", "1", "RMS over the free parameters with a standard error "
       "of |d - d_true| / std_error (Gauss-Newton solution; about 1 when the errors are right)"),
    _m("parameter_error_max_over_sigma", "fit", "1", "max over the same of |d - d_true| / std_error"),
    _m("parameter_error", "fit", "parameter unit", "d - d_true (the result's d)", per_parameter=True),
    _m("std_error", "fit", "parameter unit", "standard error of d (NaN where not identifiable)",
       per_parameter=True),
    _m("sigma_hat", "fit", "1", "residual standard deviation (whitened: about 1 with the right sigma)"),
    _m("n_iterations", "fit", "1", "Gauss-Newton iterations"),
    _m("verdict", "fit", "", "explains, warning or fails (docs/method.md); 'error' where the case "
       "raised, 'no fit' where no metric needed the fit", text=True),
    _m("calibrability", "design", "1", "C = cond(J^T J) at the design over the calibration poses, "
       "parameters in SI units (m, rad: the paper's convention); inf where rank deficient"),
    _m("calibrability_scaled", "design", "1", "C with unit-norm columns of J"),
    _m("rank", "design", "1", "numerical rank of the scaled J at the design (the rank the fit is "
       "capped by)"),
    _m("n_free", "design", "1", "free parameters (after 'identifiable' chose them)"),
    _m("predicted_validation_rms", "design", "um", "predicted positioning uncertainty (1 sigma, RMS "
       "over the validation targets) from (J^T J)^-1 with the pipeline's weights.sigma"),
    _m("predicted_validation_max", "design", "um", "the same, max over the validation targets"),
    *(_m(f"O{k}", "design", "1", f"observability index O{k}: {_O[k - 1]}, columns of J scaled to unit "
         f"norm (unit-free; 0 where rank deficient)") for k in range(1, 6)),
    *(_m(f"O{k}_si", "design", "SI", f"O{k} with the parameters in SI units (m, rad): one yardstick "
         f"for every design") for k in range(1, 6)),
    _m("run_time", "design", "s", "wall time of the case (a timing: differs from run to run)"),
])

#: Metrics that need the validation targets.
NEEDS_VALIDATION = tuple(n for n in METRICS if "validation" in n)
#: Variables that are timings: left out when two studies are compared.
TIMING = ("run_time",)


def needs_of(names) -> set:
    return {METRICS[n].needs for n in names}


def design_metrics(mech, names, cal_targets, val_targets, free_names, sigma) -> dict:
    """The ``design`` metrics among ``names``: observability of the calibration poses at the design."""
    want = [n for n in names if METRICS[n].needs == "design" and n != "run_time"]
    if not want:
        return {}
    cal = candidates_from_targets(mech, cal_targets, source="calibration targets")
    task = None
    if any(n.startswith("predicted_") for n in want):
        task = candidates_from_targets(mech, val_targets, source="validation targets")
    obs = observability(mech, cal, free=free_names, sigma=sigma, task=task)
    out = {"calibrability_scaled": obs.scaled.calibrability, "rank": obs.scaled.rank,
           "n_free": len(obs.parameter_names)}
    out.update({f"O{k}": v for k, v in enumerate(_indices(obs.scaled), 1)})
    if any(n == "calibrability" or n.endswith("_si") for n in want):
        kinds = [k for n, k in zip(mech.parameter_names, mech.parameter_kinds) if n in obs.parameter_names]
        to_si = np.array([_units.factor(u, _units.SI[k]) for k, u in zip(kinds, obs.parameter_units)])
        # Scaled parameter = parameter / D: D = 1 / to_si gives the derivatives by SI parameters.
        si = observability(mech, cal, free=free_names, sigma=sigma, scale=1.0 / to_si).scaled
        # The rank is that of the scaled J (as the solver decides it), not of the SI one.
        si = indices_of(si.singular_values, obs.scaled.rank)
        out["calibrability"] = si.calibrability
        out.update({f"O{k}_si": v for k, v in enumerate(_indices(si), 1)})
    if task is not None:
        to_um = _units.factor(mech.length_unit, "um")
        out["predicted_validation_rms"] = obs.task.rms * to_um
        out["predicted_validation_max"] = obs.task.max * to_um
    return {n: float(out[n]) for n in want}


def _indices(ind):
    return ind.o1, ind.o2, ind.o3, ind.o4, ind.o5


def positioning(mech, d, truth) -> dict:
    """Errors of the model ``d`` at the validation set ``truth`` (a noise-free Simulation).

    Per pose the length of the error vector of the length outputs (the position
    error, µm) and of the angle outputs (µrad); ``{"rms", "max"}`` and
    ``{"angle_rms", "angle_max"}`` over the poses (NaN without such outputs).
    Derived outputs (readings the machine is not sent to) are left out.
    """
    err = truth.targets - mech.forward(d, truth.data.S)
    derived = set(mech.derived_outputs)
    out = {}
    for kind, unit, label in (("length", "um", ""), ("angle", "urad", "angle_")):
        cols = [j for j, (n, k) in enumerate(zip(mech.output_names, mech.output_kinds))
                if k == kind and n not in derived]
        e = err[:, cols] * _units.factor(mech.length_unit if kind == "length" else mech.angle_unit, unit)
        per_pose = np.sqrt(np.sum(e**2, axis=1))
        out[label + "rms"] = float(np.sqrt(np.mean(per_pose**2))) if e.size else float("nan")
        out[label + "max"] = float(per_pose.max()) if e.size else float("nan")
    return out


def machine_metrics(mech, names, truth) -> dict:
    """The ``machine`` metrics: the nominal design's errors on the true machine."""
    want = [n for n in names if METRICS[n].needs == "machine"]
    if not want:
        return {}
    pos = positioning(mech, mech.nominal, truth)
    return {n: pos[n.removeprefix("validation_").removesuffix("_nominal")] for n in want}


def fit_metrics(mech, names, result, d_true, truth) -> tuple[dict, dict]:
    """The ``fit`` metrics of ``result``: ``(scalars, per-parameter vectors)``."""
    want = [n for n in names if METRICS[n].needs == "fit"]
    scalars, vectors = {}, {}
    sub = result.subspace
    d_gn = sub.d_gauss_newton if sub is not None else result.d
    if truth is not None and any(n.startswith("validation_") for n in want):
        pos = positioning(mech, result.d, truth)
        for k, v in pos.items():
            scalars[f"validation_{k}"] = v
        pos_gn = pos if sub is None else positioning(mech, d_gn, truth)
        scalars["validation_rms_gauss_newton"] = pos_gn["rms"]
        scalars["validation_max_gauss_newton"] = pos_gn["max"]
    se = result.std_error
    use = result.free & np.isfinite(se) & (se > 0)
    z = np.abs(d_gn - d_true)[use] / se[use]
    scalars["parameter_error_over_sigma"] = float(np.sqrt(np.mean(z**2))) if z.size else float("nan")
    scalars["parameter_error_max_over_sigma"] = float(z.max()) if z.size else float("nan")
    scalars["sigma_hat"] = float(result.sigma_hat)
    scalars["n_iterations"] = float(result.n_iterations)
    vectors["parameter_error"] = [float(v) for v in result.d - d_true]
    vectors["std_error"] = [float(v) for v in se]
    return ({n: scalars[n] for n in want if n in scalars},
            {n: vectors[n] for n in want if METRICS[n].per_parameter})

"""Commanding the compensated machine: inputs for targets; the compensation read back from results.nc."""

from __future__ import annotations

import json

import numpy as np

from ...core.compensation import Compensation, apply
from ...core.compensation.extended import ExtendedMechanism, terms_of
from ...core.compensation.residual_map import BOX_MARGIN, ResidualMap
from ...errors import DomainError, UserError, describe_rows
from .axes import error_axes


def command(compensation: Compensation, mechanism, targets, *, extrapolate: bool = False) -> np.ndarray:
    """The inputs ``S (n, r)`` that bring the compensated machine to ``targets (n, q)`` (mechanism units).

    ``none``: the calibrated model's inverse kinematics; ``residual_map``: the
    same with the map's correction (of the targets, or of the inputs);
    ``extended``: the extended model's inverse kinematics.  A mechanism's
    ``derived_outputs`` (readings it is not commanded to) may be NaN.

    Raises
    ------
    DomainError
        Targets the model cannot reach, or outside the region the compensation
        was fitted on (unless ``extrapolate``: maps and polynomials extrapolate badly).
    """
    V = np.array(targets, float)
    c = compensation
    if c.method == "none":
        return mechanism.inverse(c.d, V)
    if c.method == "residual_map":
        if c.map.space == "inputs":
            return apply(c, mechanism.inverse(c.d, V), extrapolate=extrapolate)
        cols = [mechanism.output_names.index(n) for n in c.map.names]
        V[:, cols] = apply(c, V[:, cols], extrapolate=extrapolate)
        return mechanism.inverse(c.d, V)
    ext = extended_mechanism(c, mechanism)
    S = ext.inverse(c.extended_d, V)
    if not extrapolate:
        _check_travel(ext, S)
    return S


def extended_mechanism(compensation: Compensation, mechanism) -> ExtendedMechanism:
    """The extended model of ``compensation`` rebuilt on ``mechanism`` (its error axes' base)."""
    declared = error_axes(mechanism)
    if declared is None:
        raise UserError(f"the compensation is an extended model, but {mechanism.name} declares no error axes")
    ext = ExtendedMechanism(declared.model, mechanism, compensation.terms)
    if tuple(ext.parameter_names) != tuple(compensation.extended_names):
        raise UserError(f"the extended model's parameters ({', '.join(compensation.extended_names)}) are "
                        f"not those {mechanism.name} builds ({', '.join(ext.parameter_names)})")
    return ext


def _check_travel(ext, S):
    bad = np.zeros(len(S), bool)
    for t in ext.terms:
        if t.kind == "legendre":
            u = 2.0 * (S[:, t.source] - t.lo) / (t.hi - t.lo) - 1.0
            bad |= np.abs(u) > 1.0 + 2 * BOX_MARGIN
    if bad.any():
        rows = np.flatnonzero(bad)
        raise DomainError(f"{len(rows)} target(s) need travel outside the range the extended model was "
                          f"fitted on: rows {describe_rows(rows)}", rows)


def from_dataset(ds) -> Compensation:
    """The :class:`Compensation` stored in a results dataset (``xarray.Dataset`` of results.nc).

    Raises
    ------
    UserError
        The results have no compensation stage.
    """
    attrs = ds.attrs
    method = _text(attrs.get("compensation_method"))
    if method is None:
        raise UserError("these results have no compensation (the pipeline had no 'compensation:' block)")
    d = np.asarray(ds["d"].values, float)
    if method == "none":
        return Compensation("none", d)
    if method == "residual_map":
        neighbors = int(attrs["map_neighbors"])
        arrays = [np.asarray(ds[k].values, float) for k in ("map_offset", "map_scale", "map_centres",
                                                             "map_values")]
        rm = ResidualMap(_text(attrs["map_space"]), tuple(_text(n) for n in ds["map_coordinate"].values),
                         *arrays, float(attrs["map_smoothing_selected"]),
                         None if neighbors < 0 else neighbors)
        return Compensation("residual_map", d, rm)
    return Compensation("extended", d, None, tuple(_text(n) for n in ds["extended_parameter"].values),
                        np.asarray(ds["d_extended"].values, float),
                        terms_of(json.loads(attrs["extended_terms"])))


def _text(value):
    """A stored name as text (netCDF readers may give bytes)."""
    if value is None:
        return None
    return value.decode() if isinstance(value, (bytes, np.bytes_)) else str(value)

"""Commanding the calibrated machine: the inputs for targets, their predicted error, the calibrated region.

The commands are the calibrated model's inverse kinematics (vectorised over
the targets), with the compensation of the results applied where they have
one (:func:`mechcal.stages.compensation.command`: a residual map corrects the
targets or the inputs so that the calibrated and compensated model reaches the
target; an extended model is commanded through its own kinematics).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..core import units as _units
from ..core.commanding import Region, commanded_columns, positional_columns, predicted_error
from ..errors import DomainError, UserError, describe_rows, warn

#: Targets per block when the Jacobians for the predicted error are evaluated (bounds the memory).
CHUNK = 20_000
#: An inverse-kinematics solution must reach its target to this, relative to the target's size.
REACH_TOLERANCE = 1e-8


class OutsideCompensation(DomainError):
    """Targets outside the region the compensation was fitted on (inside the workspace)."""


class OutsideTravel(DomainError):
    """Targets whose commands lie beyond the inputs' travel limits (the design's ``input_ranges``)."""


#: What :meth:`Commander.command` does with commands beyond the travel limits.
TRAVEL_POLICIES = ("error", "clip", "allow")


@dataclass(frozen=True)
class Commands:
    """What :meth:`LoadedResults.command` returns.

    Attributes
    ----------
    inputs : ndarray (n, r)
        The commands, in the mechanism's units.
    predicted_error : ndarray (n,)
        Standard deviation of the position reached (radial, over the positional
        outputs), from the parameters' covariance; the mechanism's length unit.
    remaining_error : float
        The compensation's cross-validated remaining error (radial RMS, with the
        measurement noise of the held-out poses), the same unit; NaN where not known.
    outside_calibrated : ndarray of bool (n,)
        Targets outside the region of the calibration poses (:attr:`region`).
    region : Region or None
        That region (None where the results do not record the poses).
    compensation : str
        The compensation applied: ``none`` (the calibrated model alone),
        ``residual_map`` or ``extended``.
    outside_travel : ndarray of bool (n,)
        Targets whose computed commands lie beyond the travel limits (with
        ``travel="clip"`` their inputs are the nearest limits, and the machine
        does not reach the target; with ``"allow"`` they are as computed).
    travel_limits : dict
        The travel limits ``input -> (low, high)`` checked (mechanism units;
        empty where the design gives none).
    """

    inputs: np.ndarray
    predicted_error: np.ndarray
    remaining_error: float
    outside_calibrated: np.ndarray
    region: Region | None
    compensation: str
    outside_travel: np.ndarray | None = None
    travel_limits: dict | None = None

    @property
    def total_error(self) -> np.ndarray:
        """``sqrt(predicted² + remaining²)`` (the predicted error alone where the remaining is not known)."""
        rest = 0.0 if math.isnan(self.remaining_error) else self.remaining_error
        return np.hypot(self.predicted_error, rest)


class Commander:
    """The commanding half of :class:`~mechcal.results.LoadedResults` (``mechanism``, ``d``, ...)."""

    @property
    def commanded_outputs(self) -> list[int]:
        """The outputs a target gives (a mechanism's ``derived_outputs`` are readings, not commanded)."""
        return commanded_columns(self.mechanism.output_names, self.mechanism.derived_outputs)

    @property
    def positional_outputs(self) -> list[int]:
        """The commanded outputs of length kind (all commanded ones where none is a length)."""
        m = self.mechanism
        return positional_columns(m.output_names, m.output_kinds, m.derived_outputs)

    @property
    def needs_start(self) -> bool:
        """True where the inverse kinematics is not square (more inputs than commanded outputs)."""
        return len(self.mechanism.input_names) != len(self.commanded_outputs)

    @functools.cached_property
    def region(self) -> Region | None:
        """The calibrated region: the convex hull (or box) of the calibration poses' positional outputs.

        As the results record it (computed when they were written); None where they do not.
        """
        v, attrs = self.stored.variables, self.attrs
        if "region_lower" not in v:
            return None
        names = list(self.mechanism.output_names)
        coords = [str(n) for n in v["region_coordinate"]]
        if any(n not in names for n in coords):
            raise UserError(f"the calibrated region's coordinates ({', '.join(coords)}) are not outputs of "
                            f"{self.mechanism.name}", str(self.stored.path))
        facets = v.get("region_facets")
        return Region(tuple(names.index(n) for n in coords), str(attrs["region_method"]),
                      str(attrs.get("region_note", "")), np.asarray(v["region_lower"], float),
                      np.asarray(v["region_upper"], float), float(attrs["region_margin"]),
                      None if facets is None or facets.size == 0 else np.asarray(facets, float))

    @property
    def remaining_error(self) -> float:
        """The compensation's cross-validated remaining error (radial RMS, mechanism length unit), or NaN."""
        attrs, v = self.attrs, self.stored.variables
        method = attrs.get("compensation_method")
        if method is None or "compensation_cv_rms" not in v:
            return float("nan")
        names = [str(n) for n in v.get("compensation_candidate", [])]
        if method not in names:
            return float("nan")
        rms = float(v["compensation_cv_rms"][names.index(method)])
        unit = self.mechanism.length_unit
        to_mech = _units.factor(attrs.get("length_unit", unit), unit)
        return rms * to_mech * math.sqrt(len(self.positional_outputs))

    def inputs_for(self, V, start=None, compensate: bool = True, extrapolate: bool = False):
        """``(inputs, compensation applied)`` for targets ``V`` (mechanism units): what :meth:`command`
        sends, without the predicted error and the region (raises DomainError by row)."""
        mech = self.mechanism
        comp = self.compensation if compensate else None
        if comp is not None and comp.method != "none":
            if start is not None:
                raise UserError(f"a compensated {mech.name} is commanded from its own start values; "
                                f"start values cannot be given with the compensation "
                                f"{comp.method!r} (command without it: compensate=False / "
                                f"--no-compensation)")
            from ..stages.compensation import command

            self.inputs_for(V, None, False, extrapolate)       # the workspace first: its own error
            try:
                return command(comp, mech, V, extrapolate=extrapolate), comp.method
            except DomainError as exc:
                what = exc.bare_message.split(": rows")[0]
                raise OutsideCompensation(f"{what} (the compensation {comp.method!r} is not extrapolated "
                                          f"unless asked: extrapolate=True / --extrapolate): rows "
                                          f"{describe_rows(exc.poses)}", exc.poses) from None
        if self.needs_start and start is None:
            r, q = len(mech.input_names), len(self.commanded_outputs)
            raise UserError(f"{mech.name} has {r} inputs for {q} commanded outputs: its inverse kinematics "
                            f"is not unique and cannot be commanded without start values (give the inputs "
                            f"{', '.join(mech.input_names)} near each target)")
        with np.errstate(all="ignore"):
            S = mech.inverse(self.d, V, start) if start is not None else mech.inverse(self.d, V)
        S = np.asarray(S, float)
        bad = ~np.isfinite(S).all(axis=1)
        if not bad.any() and not (set(self.commanded_outputs) ^ set(range(V.shape[1]))):
            with np.errstate(all="ignore"):
                f, _ = mech.evaluate_f(self.d, S, V)
            bad = ~(np.abs(f).max(axis=1) <= REACH_TOLERANCE * (1.0 + np.abs(V).max(axis=1)))
        if bad.any():
            rows = np.flatnonzero(bad)
            raise DomainError(f"{len(rows)} target(s) outside the workspace of {mech.name} (no inverse "
                              f"kinematics): rows {describe_rows(rows)}", rows)
        return S, "none"

    def command(self, targets, start=None, *, compensate: bool = True, extrapolate: bool = False,
                travel: str = "error") -> Commands:
        """The inputs that bring the calibrated (and compensated) machine to ``targets``.

        Parameters
        ----------
        targets : array_like (n, q)
            Target outputs in the mechanism's units (NaN for the outputs the
            mechanism lists in ``derived_outputs``).
        start : array_like (n, r), optional
            Start values of the inputs, per target: needed where the inverse
            kinematics is not square (a 6-joint arm measured in position),
            optional elsewhere (Newton's start, e.g. the arm's configuration).
        compensate : bool
            Apply the results' compensation, where they have one.
        extrapolate : bool
            Let the compensation extrapolate beyond the region it was fitted on.
        travel : {"error", "clip", "allow"}
            Commands beyond the travel limits of the design's ``input_ranges``:
            an error (:class:`OutsideTravel`, by row), the nearest limit
            (``clip``), or as computed (``allow``); the last two flagged in
            ``outside_travel`` and counted in a warning.

        Returns
        -------
        Commands
            The targets outside the calibrated region are flagged, and warned
            about with their count.

        Raises
        ------
        DomainError
            Targets outside the workspace (no inverse kinematics), by row.
        OutsideTravel
            Commands beyond the travel limits (``travel="error"``), by row.
        """
        mech = self.mechanism
        V = np.array(targets, dtype=float, ndmin=2)
        q = len(mech.output_names)
        if V.ndim != 2 or V.shape[1] != q:
            raise UserError(f"targets: expected shape (n, {q}) ({', '.join(mech.output_names)}), got "
                            f"{np.shape(targets)}")
        cols = self.commanded_outputs
        bad = ~np.isfinite(V[:, cols]).all(axis=1)
        if bad.any():
            raise UserError(f"targets: not finite at rows {describe_rows(np.flatnonzero(bad))}")
        if start is not None:
            start = np.array(start, dtype=float)
            if start.shape != (len(V), len(mech.input_names)):
                raise UserError(f"start: expected shape ({len(V)}, {len(mech.input_names)}), got "
                                f"{start.shape}")
        if travel not in TRAVEL_POLICIES:
            raise UserError(f"travel: expected one of {', '.join(TRAVEL_POLICIES)}, got {travel!r}")
        S, method = self.inputs_for(V, start, compensate, extrapolate)
        S, beyond, limits = self._travel(S, travel)
        reached = V
        if beyond.any() and travel == "clip":          # the error where the clipped commands lead
            reached = V.copy()
            reached[beyond] = self.mechanism.forward(self.d, S[beyond])
        error = self._predicted_error(S, reached)
        region = self.region
        outside = np.zeros(len(V), bool) if region is None else ~region.inside(V)
        if region is None:
            warn("these results do not record their calibration poses: the targets were not "
                 "checked against the calibrated region", UserWarning)
        elif outside.any():
            names = ", ".join(mech.output_names[j] for j in region.columns)
            warn(f"{int(outside.sum())} of {len(V)} targets outside the calibrated region (the "
                 f"{region.method} of the calibration poses' {names}): flagged outside_calibrated",
                 UserWarning)
        remaining = self.remaining_error if method != "none" else float("nan")
        return Commands(S, error, remaining, outside, region, method, beyond, limits)

    def _travel(self, S, travel):
        """``(S, beyond, limits)``: the commands checked against the travel limits (clipped with
        ``clip``); raises :class:`OutsideTravel` with ``error``."""
        mech = self.mechanism
        limits = mech.input_ranges
        beyond = np.zeros(len(S), bool)
        if not limits:
            return S, beyond, limits
        cols = [mech.input_names.index(n) for n in limits]
        lo, hi = (np.array([limits[n][k] for n in limits]) for k in (0, 1))
        over = (S[:, cols] < lo) | (S[:, cols] > hi)
        beyond = over.any(axis=1)
        if not beyond.any():
            return S, beyond, limits
        rows = np.flatnonzero(beyond)
        i, j = rows[0], int(np.flatnonzero(over[rows[0]])[0])
        name, unit = mech.input_names[cols[j]], mech.units_of((mech.input_kinds[cols[j]],))[0]
        what = (f"{len(rows)} target(s) beyond the travel limits of {mech.name} (e.g. {name} = "
                f"{S[i, cols[j]]:.6g} {unit}, travel {lo[j]:g} ... {hi[j]:g} {unit})")
        if travel == "error":
            raise OutsideTravel(f"{what}: rows {describe_rows(rows)}", rows)
        if travel == "clip":
            S = S.copy()
            S[:, cols] = np.clip(S[:, cols], lo, hi)
        done = ("commanded at the nearest travel limit (the target is not reached)" if travel == "clip"
                else "commanded as computed")
        warn(f"{what}: {done}; flagged outside_travel", UserWarning)
        return S, beyond, limits

    def _predicted_error(self, S, V) -> np.ndarray:
        """Per target, the parameters' covariance propagated to the position (chunked)."""
        mech, d = self.mechanism, self.d
        use = self.calibrated & np.isfinite(np.diag(self.covariance))
        C = np.where(np.isfinite(self.covariance), self.covariance, 0.0)
        out = np.empty(len(V))
        for a in range(0, len(V), CHUNK):
            s, v = S[a:a + CHUNK], V[a:a + CHUNK].copy()
            missing = ~np.isfinite(v)
            if missing.any():        # the readings of derived outputs: where the machine is
                v = np.where(missing, mech.forward(d, s), v)
            _, jd, _, jv = mech.evaluate(d, s, v)       # (the commands are in the domain: checked above)
            out[a:a + CHUNK] = predicted_error(jd, jv, C, use, self.positional_outputs)
        return out

    def forward(self, inputs) -> np.ndarray:
        """The calibrated model's outputs ``(n, q)`` for ``inputs (n, r)`` (mechanism units)."""
        return self.mechanism.forward(self.d, np.atleast_2d(np.asarray(inputs, float)))

"""What the reports show beside the Result: each data set's errors before and after, and where its poses are.

The Result holds the calibration's residuals at the solution and the
validation's before and after.  With the mechanism and the data (the
pipeline has both) the report also shows the calibration data at the design
values, the selection data, the measured positions of the poses (for the
error-vector plots) and the straightness of data with line labels.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..core.calibrate import validation_result
from ..core.capabilities import Capabilities
from ..core.data import missing_outputs, report_factors
from ..core.poses import solve_outputs
from ..core.units import factor
from ..errors import UserError
from ..plugins import registry
from ..stages.calibration.report_errors import Outputs, SetErrors
from .truth import Truth, read_truth

#: Above this many poses the errors at the design values are not recomputed (the
#: table then shows the first iteration's RMS and max over every channel).
MAX_RECOMPUTED = 200_000
#: The roles of the data sets, in the order the report shows them.
ROLES = ("calibration", "selection", "validation")


@dataclass(frozen=True)
class DataSetView:
    """One data set as the report shows it.

    Attributes
    ----------
    errors : SetErrors
    source : str
    position : ndarray (n, k) or None
        The measured (self-calibration: estimated) length outputs of each pose,
        in the data's length unit.
    position_names : tuple of str
    line : ndarray (n,) of str or None
    straightness : (float, float) or None
        Before and after (the data's length unit), where the data have lines.
    compensated : (str, ndarray (n, m)) or None
        After the compensation stage's method (its label and the residuals,
        the data's units), where it applied one to these outputs.
    """

    errors: SetErrors
    source: str = ""
    position: np.ndarray | None = None
    position_names: tuple = ()
    line: np.ndarray | None = None
    straightness: tuple | None = None
    compensated: tuple | None = None

    @property
    def role(self) -> str:
        return self.errors.role


@dataclass(frozen=True)
class Evidence:
    """Every data set the report shows, and which residual channels form a vector.

    Attributes
    ----------
    sets : tuple of DataSetView
        The calibration data first.
    columns : tuple of int
        Residual channels that are coordinates of a measured point (explicit
        mechanisms): their vector's length is the distance.
    vector : tuple of int
        The two residual channels drawn as arrows over ``position_names[:2]``
        (empty: none pair with the positions).
    notes : tuple of str
        What could not be shown and why.
    outputs : Outputs or None
        The mechanism's outputs, whose errors the sets' ``outputs`` hold
        (None where the mechanism is not known).
    groups : dict or None
        The mechanism's ``parameter_groups()`` (the parameter table's groups), or None.
    truth : Truth or None
        The calibration data's truth (simulated data), re-expressed where the fit held parameters
        the truth moves (:func:`~mechcal.report.truth.read_truth`): read once for every report.
    """

    sets: tuple
    columns: tuple = ()
    vector: tuple = ()
    notes: tuple = field(default=())
    outputs: Outputs | None = None
    groups: dict | None = None
    truth: Truth | None = None

    def get(self, role: str):
        return next((s for s in self.sets if s.role == role), None)


def _outputs_of(result, mechanism):
    """``(explicit, output names, output kinds)`` of the result's mechanism (class attributes without it)."""
    if mechanism is not None:
        return bool(mechanism.explicit), tuple(mechanism.output_names), \
            tuple(mechanism.output_kinds)
    info = registry().mechanisms.get(result.mechanism)
    cls = getattr(info, "cls", None)
    outputs = getattr(cls, "outputs", None)
    if not isinstance(outputs, dict):
        return False, (), ()
    explicit = getattr(cls, "explicit", False)
    if not isinstance(explicit, bool):      # decided by the instance (generated code): by the names
        constraints = getattr(cls, "constraints", None)
        explicit = not isinstance(constraints, dict) or list(constraints) == list(outputs)
    return explicit, tuple(outputs), tuple(outputs.values())


def _positions(mechanism, data, names_kinds, estimated=None):
    names, kinds = names_kinds
    cols = [j for j, k in enumerate(kinds) if k == "length"]
    if mechanism is None or data is None or not cols:
        return None, ()
    V = data.V[:, cols] * factor(mechanism.length_unit, data.length_unit)
    if estimated is not None:
        est = estimated.value[:, cols]
        V = np.where(np.isnan(V), est, V)
    return V, tuple(names[j] for j in cols)


def _straightness(mechanism, data, errors: SetErrors, explicit: bool):
    """Before and after, by the registered ``straightness`` objective (the subspace stage's rule)."""
    if not explicit or data is None or data.line is None or not np.any(np.asarray(data.line) != ""):
        return None
    if errors.before is None or data.V.shape[1] != errors.after.shape[1] or np.isnan(data.V).any():
        return None
    try:
        obj = registry().objective_class("straightness")()
        fn = obj.prepare(data.V * factor(mechanism.length_unit, data.length_unit), data.line, data.source)
        before, after = fn(np.stack([errors.before, errors.after]))
    except UserError:
        return None
    return float(before), float(after)


def collect(result, mechanism=None, data=None) -> Evidence:
    """The :class:`Evidence` of ``result``.

    Parameters
    ----------
    mechanism : Mechanism, optional
        The calibrated mechanism (without it: the Result's residuals only).
    data : dict or Measurements, optional
        The data sets by role (``calibration``, ``selection``, ``validation``),
        or the calibration data alone.
    """
    if data is not None and not isinstance(data, dict):
        data = {"calibration": data}
    data = data or {}
    explicit, out_names, out_kinds = _outputs_of(result, mechanism)
    names = result.constraint_names
    columns = tuple(j for j, (n, k) in enumerate(zip(names, result.constraint_kinds))
                    if explicit and k == "length" and n in out_names)
    columns = columns if len(columns) >= 2 else ()
    notes, sets = [], []
    outputs = None
    if out_names:
        position = tuple(j for j, k in enumerate(out_kinds) if k == "length")
        outputs = Outputs(out_names, out_kinds, position if len(position) >= 2 else (), not explicit,
                          _points(mechanism, out_names))
    for role in ROLES:
        ds = data.get(role)
        errors = _errors_of(result, role, mechanism, ds, notes)
        if errors is None:
            continue
        errors = _blank_lost(result, errors, mechanism, ds)
        if outputs is not None:
            errors = _with_outputs(result, errors, outputs, mechanism, ds, notes)
        pos, pos_names = _positions(mechanism, ds, (out_names, out_kinds),
                                    result.outputs if role == "calibration" else None)
        sets.append(DataSetView(errors, getattr(ds, "source", ""), pos, pos_names,
                                None if ds is None else ds.line,
                                _straightness(mechanism, ds, errors, explicit),
                                _compensated(result, mechanism, ds, explicit)))
    vector = ()
    if explicit and sets and sets[0].position_names:
        pair = [names.index(n) for n in sets[0].position_names[:2] if n in names]
        vector = tuple(pair) if len(pair) == 2 else ()
    groups = mechanism.parameter_groups() if isinstance(mechanism, Capabilities) else None
    truth = read_truth(result, mechanism or mechanism_of(result), data.get("calibration"))
    return Evidence(tuple(sets), columns, vector, tuple(notes), outputs, groups, truth)


def mechanism_of(result):
    """The result's mechanism rebuilt from its design (for the invariants of the truth), or None."""
    if result.design is None:
        return None
    info = registry().mechanisms.get(result.mechanism)
    try:
        return info.cls(result.design) if info is not None else None
    except Exception:  # noqa: BLE001 - without it the truth's invariants are just not compared
        return None


def _points(mechanism, out_names) -> tuple:
    """The output columns of each of a mechanism's measured points, where it declares two or more."""
    frames = mechanism.frames if isinstance(mechanism, Capabilities) else None   # (or a stand-in)
    points = tuple(p.outputs for p in frames.points) if frames is not None else ()
    if len(points) < 2 or not all(n in out_names for p in points for n in p):
        return ()
    return tuple(tuple(out_names.index(n) for n in p) for p in points)


def _blank_lost(result, errors: SetErrors, mechanism, ds) -> SetErrors:
    """``errors`` with the residuals of lost markers' readings NaN: the fit drops those equations
    (zero residual), and a table or ranking must not count them as errors of zero."""
    if mechanism is None or ds is None or len(errors.pose) != ds.n:
        return errors
    miss = missing_outputs(mechanism, ds)
    if miss is None:
        return errors
    names = list(mechanism.output_names)
    cols = [(j, names.index(n)) for j, n in enumerate(result.constraint_names) if n in names]
    blank = np.zeros(errors.after.shape, bool)
    for j, k in cols:
        blank[:, j] = miss[:, k]

    def nan(R):
        return None if R is None else np.where(blank, np.nan, R)

    return replace(errors, after=nan(errors.after), before=nan(errors.before))


def _with_outputs(result, errors: SetErrors, outputs: Outputs, mechanism, ds, notes) -> SetErrors:
    """``errors`` with the measured outputs' errors, before and after (NaN where not measured)."""
    measured = _measured(result, errors, outputs, ds)
    if measured is None or not measured.any():
        return replace(errors, outputs=None if measured is None else np.full(measured.shape, np.nan))
    if not outputs.through_model:          # explicit: the output channels' residuals
        cols = [list(result.constraint_names).index(n) if n in result.constraint_names else -1
                for n in outputs.names]
        if min(cols) < 0:
            return errors

        def pick(R):
            return None if R is None else np.where(measured, R[:, cols], np.nan)

        return replace(errors, outputs=pick(errors.after), outputs_before=pick(errors.before))
    if mechanism is None or ds is None or ds.n > MAX_RECOMPUTED:
        return errors
    est = result.outputs.value if errors.role == "calibration" and result.outputs is not None else None
    try:
        after = model_output_errors(mechanism, result.d, ds, est)
        before = model_output_errors(mechanism, result.d_nominal, ds, est)
    except (UserError, ValueError, np.linalg.LinAlgError) as exc:
        notes.append(f"{errors.role} data: the model's outputs at the measured inputs: "
                     f"{getattr(exc, 'bare_message', exc)}")
        return errors
    return replace(errors, outputs=after, outputs_before=before)


def _measured(result, errors, outputs, ds):
    """Which outputs each pose measures ``(n, q)``: from the data, else (the calibration data) from
    the estimated outputs, else every one."""
    if ds is not None and ds.V.shape[1] == len(outputs.names):
        return np.isfinite(ds.V)
    if errors.role == "calibration" and result.outputs is not None \
            and result.outputs.value.shape[1] == len(outputs.names):
        return ~np.isfinite(result.outputs.value)
    return np.ones((len(errors.pose), len(outputs.names)), bool)   # without the data: as fitted


def model_output_errors(mechanism, d, data, estimated=None) -> np.ndarray:
    """Measured outputs minus the model's outputs at the measured inputs ``(n, q)``, in the data's
    units; NaN where a pose does not measure an output.

    The model's outputs are its closed-form forward kinematics where it has
    them; else they solve the constraints for every output from the
    inputs alone (least squares where the constraints are redundant: a
    seventh leg), starting from the measured outputs (the estimated ones, or
    the mechanism's start, where not measured).
    """
    V = np.asarray(data.V, float)
    measured = np.isfinite(V)
    rows = np.flatnonzero(measured.any(axis=1))
    U = np.full(V.shape, np.nan)
    if rows.size == 0:
        return U
    S = data.S[rows]
    start = V[rows].copy()
    fac = report_factors(mechanism.output_kinds, mechanism, data.length_unit, data.angle_unit)
    if not measured[rows].all():
        guess = estimated[rows] / fac if estimated is not None else mechanism.initial_outputs(d, S)
        guess = np.zeros_like(start) if guess is None else np.asarray(guess, float)
        start = np.where(measured[rows], start, np.nan_to_num(guess))
    if mechanism.supports("forward_kinematics"):
        # Closed form: a Newton solve of the constraints from the measured outputs fails where they
        # are far from the model's (a pose-measured arm at the design values, its base frame unknown).
        with np.errstate(all="ignore"):
            model = np.asarray(mechanism.forward(np.asarray(d, float), S), float)
    else:
        model = solve_outputs(mechanism, np.asarray(d, float), S, start, np.arange(V.shape[1]),
                              what="the model's outputs at the measured inputs")
    U[rows] = (V[rows] - model) * fac
    return np.where(measured, U, np.nan)


def _errors_of(result, role, mechanism, ds, notes):
    if role == "validation" and result.validation is not None:
        v = result.validation
        return SetErrors(role, v.pose, v.residual, v.residual_nominal)
    if role == "calibration":
        overall = (float(result.residual_rms[0]), float(result.residual_max[0]))
        before = None
        if mechanism is not None and ds is not None and ds.n <= MAX_RECOMPUTED:
            try:
                before = validation_result(mechanism, result.d, result.d_nominal, ds).residual_nominal
            except UserError as exc:
                notes.append(f"calibration data at the design values: {exc.bare_message}")
        return SetErrors(role, result.pose, result.residual, before, overall)
    if ds is None or mechanism is None or ds.n > MAX_RECOMPUTED:
        return None
    try:
        v = validation_result(mechanism, result.d, result.d_nominal, ds)
    except UserError as exc:
        notes.append(f"{role} data: {exc.bare_message}")
        return None
    return SetErrors(role, v.pose, v.residual, v.residual_nominal)


def _compensated(result, mechanism, ds, explicit):
    """The residuals after the compensation stage's method (explicit mechanisms: outputs = channels)."""
    o = result.stages.get("compensation")
    if o is None or mechanism is None or ds is None or not explicit or ds.self_calibration:
        return None
    from ..core.compensation.cross_validation import output_error
    from ..stages.compensation.choose import LABELS

    c = o.compensation
    try:
        if c.method == "residual_map":
            rm = c.map
            if rm.space == "inputs":
                U = output_error(mechanism, c.d, ds.S + rm.field(ds.S), ds.V)
            else:
                cols = [mechanism.output_names.index(n) for n in rm.names]
                U = output_error(mechanism, c.d, ds.S, ds.V)
                U[:, cols] -= rm.field(ds.V[:, cols])
        elif c.method == "extended":
            U = output_error(o.extended_mechanism, o.extended.d, ds.S, ds.V)
        else:
            return None
    except (UserError, ValueError):
        return None
    names = list(mechanism.output_names)
    f = factor(mechanism.length_unit, ds.length_unit)
    R = np.full((ds.n, len(result.constraint_names)), np.nan)
    for j, n in enumerate(result.constraint_names):
        if n in names and result.constraint_kinds[j] == "length":
            R[:, j] = U[:, names.index(n)] * f
    return f"compensated ({LABELS.get(c.method, c.method)})", R

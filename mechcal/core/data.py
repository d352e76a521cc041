"""Measurements: inputs and outputs of many poses, in the mechanism's units."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import GrossError, UserError, describe_rows
from . import units as _units
from .common import median


@dataclass(frozen=True, eq=False)
class Measurements:
    """Measured poses of one mechanism.

    Attributes
    ----------
    S : ndarray, shape (n, r)
        Input coordinates, in the mechanism's units.
    V : ndarray, shape (n, q)
        Output coordinates, in the mechanism's units.
    pose : ndarray of int, shape (n,)
        Pose labels (the ``pose`` column of the file, else 0..n-1).
    length_unit, angle_unit : str
        The units of the source data; residuals are reported in them.
    source : str
        File the data came from (or ``"<array>"``).
    sha256 : str
        Hash of the source file's bytes (or of the arrays).
    line : ndarray of str, shape (n,), optional
        Line labels for straightness tests, where the data has a ``line`` column.
    unmeasured : tuple of str
        Outputs the data do not measure (self-calibration: each pose's value is
        an unknown estimated with the parameters); their columns of ``V`` hold
        NaN.  Empty for an externally measured data set.  For data combined
        from several files (:func:`combine`): the outputs some file lacks.
    blocks : tuple of Block
        The poses of each source file, with what each measures (empty: one
        block, the whole data set; see :attr:`parts`).
    orientation : str
        The form the source gave the orientation outputs in (``rotation_vector``,
        ``rpy``, ``quaternion``; :mod:`mechcal.io.orientation`), ``""`` if none;
        combined data: the forms of the files, joined with ``+``.
    """

    S: np.ndarray
    V: np.ndarray
    pose: np.ndarray
    length_unit: str = "mm"
    angle_unit: str = "rad"
    source: str = "<array>"
    sha256: str = ""
    line: np.ndarray | None = field(default=None)
    unmeasured: tuple = ()
    blocks: tuple = ()
    orientation: str = ""

    @property
    def n(self) -> int:
        return self.S.shape[0]

    @property
    def parts(self) -> tuple:
        """The blocks of poses that measure the same channels (one block for one file)."""
        return self.blocks or (Block(0, self.n, tuple(self.unmeasured), self.source, self.sha256),)

    @property
    def source_file(self) -> np.ndarray:
        """The source of each pose ``(n,)`` (str): a pose is identified by its file and its label, so
        that files combined by :func:`combine` may use the same labels."""
        parts = self.parts
        if len(parts) == 1 and (parts[0].start, parts[0].stop) == (0, self.n) and self.n:
            # (the loop's result, without its copies)
            return np.repeat(np.array([parts[0].source], dtype=object).astype(str), self.n)
        out = np.empty(self.n, dtype=object)
        for b in parts:
            out[b.start:b.stop] = b.source
        return out.astype(str)

    def units_of(self, kinds) -> tuple:
        """The data's unit of each kind (``length`` or ``angle``) in ``kinds``."""
        return tuple(self.length_unit if k == "length" else self.angle_unit for k in kinds)

    @property
    def self_calibration(self) -> bool:
        """Whether some poses have unmeasured outputs (estimated with the parameters)."""
        return any(b.unmeasured for b in self.parts)

    def subset(self, rows) -> "Measurements":
        rows = np.asarray(rows)
        if rows.dtype == bool:
            rows = np.flatnonzero(rows)
        blocks = ()
        if self.blocks:
            owner = np.empty(self.n, int)
            for k, b in enumerate(self.blocks):
                owner[b.start:b.stop] = k
            ids = owner[rows]
            cuts = np.flatnonzero(np.diff(ids)) + 1
            starts, stops = np.r_[0, cuts], np.r_[cuts, ids.size]
            blocks = tuple(replace(self.blocks[ids[a]], start=int(a), stop=int(b))
                           for a, b in zip(starts, stops) if b > a)
        return replace(self, S=self.S[rows], V=self.V[rows], pose=self.pose[rows],
                       line=None if self.line is None else self.line[rows], blocks=blocks)


@dataclass(frozen=True)
class Block:
    """Consecutive poses ``start:stop`` from one source that measure the same channels."""

    start: int
    stop: int
    unmeasured: tuple
    source: str
    sha256: str

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)


def combine(datasets) -> Measurements:
    """One data set from several (e.g. externally measured poses and self-measured ones).

    Each keeps the channels it measures (a :class:`Block`); residuals are
    reported in the first one's units.  A pose is identified by its source
    and its label (:attr:`Measurements.source_file`): two files may use the
    same labels (each numbered from 0); the same data given twice is an
    error.  Sources that share a name (in-memory data, ``<simulated>``) are
    told apart by their position, ``<simulated> [2]``.
    """
    datasets = list(datasets)
    if not datasets:
        raise UserError("no data given", key="data")
    if len(datasets) == 1:
        return datasets[0]
    seen = {}
    for k, data in enumerate(datasets):
        digest = data.sha256 or hashlib.sha256(np.ascontiguousarray(data.S).tobytes()
                                               + np.ascontiguousarray(data.V).tobytes()).hexdigest()
        key = (data.source, digest, tuple(np.asarray(data.pose)[:1]))
        if key in seen:
            raise UserError(f"the data {data.source} are given twice (data sets {seen[key] + 1} and "
                            f"{k + 1}, the same poses): each pose is identified by its file and its pose "
                            f"label", key="data")
        seen.setdefault(key, k)
    first = datasets[0]
    names = [b.source for data in datasets for b in data.parts]
    blocks, start, j = [], 0, 0
    for data in datasets:
        for b in data.parts:
            source = b.source if names.count(b.source) == 1 else f"{b.source} [{j + 1}]"
            blocks.append(replace(b, start=b.start + start, stop=b.stop + start, source=source))
            j += 1
        start += data.n
    pose = np.concatenate([np.asarray(d.pose) for d in datasets])
    lines = [d.line for d in datasets]
    line = None if all(x is None for x in lines) else np.concatenate(
        [np.full(d.n, "", dtype=object) if d.line is None else np.asarray(d.line, dtype=object)
         for d in datasets])
    unmeasured = tuple(dict.fromkeys(n for d in datasets for n in d.unmeasured))
    sha = hashlib.sha256("".join(b.sha256 for b in blocks).encode()).hexdigest()
    forms = "+".join(dict.fromkeys(d.orientation for d in datasets if d.orientation))
    return Measurements(np.vstack([d.S for d in datasets]), np.vstack([d.V for d in datasets]), pose,
                        first.length_unit, first.angle_unit, " + ".join(b.source for b in blocks), sha,
                        line, unmeasured, tuple(blocks), forms)


def from_arrays(mechanism, S, V, *, units=None, pose=None, source="<array>") -> Measurements:
    """Measurements from arrays given in ``units`` (default: the mechanism's own).

    Parameters
    ----------
    mechanism : Mechanism
    S : array_like, shape (n, r)
    V : array_like, shape (n, q)
    units : dict, optional
        ``{"length": ..., "angle": ...}`` of the arrays.

    NaN is allowed in the position of a measured point (a lost marker:
    :func:`missing_outputs`), nowhere else.
    """
    units = dict(units or {})
    length = units.get("length", mechanism.length_unit)
    angle = units.get("angle", mechanism.angle_unit)
    S = np.array(S, dtype=float, ndmin=2)
    V = np.array(V, dtype=float, ndmin=2)
    s = mechanism.shape
    if S.shape[1] != s["r"] or V.shape[1] != s["q"] or S.shape[0] != V.shape[0]:
        raise UserError(f"expected S of shape (n, {s['r']}) and V of shape (n, {s['q']}), "
                        f"got {S.shape} and {V.shape}", source)
    S = S * channel_factors(mechanism.input_kinds, mechanism, length, angle)
    V = V * channel_factors(mechanism.output_kinds, mechanism, length, angle)
    lost = np.zeros(V.shape, bool)           # a marker's coordinates may be NaN (a lost marker)
    for cols in marker_groups(mechanism):
        lost[:, list(cols)] = np.isnan(V[:, list(cols)])
    check_finite(np.hstack([S, np.where(lost, 0.0, V)]), mechanism.input_names + mechanism.output_names,
                 source)
    V = drop_lost_markers(mechanism, V)[0]
    pose = np.arange(S.shape[0]) if pose is None else np.asarray(pose)
    h = hashlib.sha256(S.tobytes() + V.tobytes()).hexdigest()
    return Measurements(S, V, pose, length, angle, source, h)


def channel_factors(kinds, mechanism, length, angle):
    """Factors from data units to mechanism units, per channel."""
    to = {"length": _units.factor(length, mechanism.length_unit),
          "angle": _units.factor(angle, mechanism.angle_unit)}
    return np.array([to[k] for k in kinds])


def report_factors(kinds, mechanism, length, angle):
    """Factors from mechanism units back to the data's units, per channel."""
    return 1.0 / channel_factors(kinds, mechanism, length, angle)


def check_finite(values, names, source, first_row=0):
    """Raise naming the first row and column with NaN or inf."""
    bad = ~np.isfinite(values)
    if bad.any():
        rows, cols = np.nonzero(bad)
        raise UserError(f"column {names[cols[0]]!r} is {float(values[rows[0], cols[0]])!r}; "
                        f"non-finite values in rows {describe_rows(np.unique(rows) + first_row)}",
                        f"{source}: row {rows[0] + first_row}")


def extent(mechanism, data, kind="length", data_units=True) -> float:
    """The largest spread (max - min) of the measured outputs (else inputs) of ``kind``.

    The size of the workspace the data cover: a yardstick for residuals; in
    the data's units (else the mechanism's).
    """
    for kinds, values in ((mechanism.output_kinds, data.V), (mechanism.input_kinds, data.S)):
        cols = [j for j, k in enumerate(kinds) if k == kind]
        if not cols:
            continue
        v = values[:, cols]
        finite = np.isfinite(v)
        counted = finite.sum(axis=0) > 1       # a column with fewer than two values spans nothing
        if not counted.any():
            continue
        if not counted.all():
            cols = [j for j, c in zip(cols, counted) if c]
            v, finite = v[:, counted], finite[:, counted]
        if data_units:
            v = v * report_factors([kinds[j] for j in cols], mechanism, data.length_unit, data.angle_unit)
        if finite.all():
            return float((v.max(axis=0) - v.min(axis=0)).max())
        return float((np.nanmax(v, axis=0) - np.nanmin(v, axis=0)).max())
    return float("inf")


def check_gross_errors(residual, data: Measurements, factor: float, unit) -> None:
    """Raise naming the poses whose residual exceeds ``factor`` times the median pose residual.

    Run at the start values: a good row is off by the manufacturing errors,
    a wrong row (a typo, a swapped row) by far more.  ``factor <= 0`` disables
    it (a robust loss fits around such poses instead).  Data where *every*
    pose is off are found by :func:`mechcal.stages.calibration.diagnosis.every_pose_off`
    before the fit and by the verdict after it.  Each block of poses (a file,
    with its own measured channels) has its own median: a self-measured pose's
    residual (an encoder's, in rad) says nothing of what a measured position's
    (in mm) should be.  ``unit``: the residuals' unit, or one per column (a value is
    said in the unit of the column it comes from).
    """
    if residual.size == 0 or factor <= 0:
        return
    per_pose = np.abs(residual).max(axis=1)
    typical = np.zeros(per_pose.size)
    for b in data.parts:
        if b.stop > b.start:
            typical[b.start:b.stop] = median(per_pose[b.start:b.stop])
    bad = np.flatnonzero((typical > 0) & (per_pose > factor * typical))
    if bad.size:
        units = [unit] * residual.shape[1] if isinstance(unit, str) else list(unit)

        def unit_at(pose):          # the unit of the column a pose's largest residual is in
            return units[int(np.argmax(np.abs(residual[pose])))]

        b = next(b for b in data.parts if b.start <= bad[0] < b.stop)
        middle = b.start + int(np.argsort(per_pose[b.start:b.stop])[(b.stop - b.start) // 2])
        typical, typical_unit = float(typical[bad[0]]), unit_at(middle)
        worst = bad[np.argmax(per_pose[bad])]
        worst_unit = unit_at(worst)
        raise GrossError(
            f"gross error: {bad.size} pose(s) have residuals more than {factor:g} times the median "
            f"({typical:.4g} {typical_unit}) at the start values, up to {per_pose[worst]:.4g} "
            f"{worst_unit} at pose {data.pose[worst]}: poses {describe_rows(data.pose[bad])} (a wrong "
            f"row? a robust loss (solver.loss) fits around them; solver.outlier_factor: 0 accepts them)",
            data.source)


def marker_groups(mechanism, unmeasured=()) -> tuple:
    """Output indices ``(i, j, k)`` of each measured point's position (the mechanism's frames' points),
    less those with an unmeasured output; () for a mechanism that declares no frames.

    Only these outputs may be NaN in data that measure them: a marker motion
    capture lost in a pose (:func:`missing_outputs`).
    """
    frames = mechanism.frames
    if frames is None:
        return ()
    names = list(mechanism.output_names)
    return tuple(tuple(names.index(n) for n in p.outputs) for p in frames.points
                 if not set(p.outputs) & set(unmeasured))


def drop_lost_markers(mechanism, V, unmeasured=()):
    """``V`` with every marker that lacks a coordinate in a pose lacking all three; the mask ``(n, K)``."""
    groups = marker_groups(mechanism, unmeasured)
    lost = np.zeros((len(V), len(groups)), bool)
    if not groups or not np.isnan(V).any():
        return V, lost
    V = V.copy()
    for k, cols in enumerate(groups):
        lost[:, k] = np.isnan(V[:, list(cols)]).any(axis=1)
        V[np.ix_(lost[:, k], list(cols))] = np.nan
    return V, lost


def missing_outputs(mechanism, data: Measurements):
    """The measured outputs a pose lacks, ``(n, q)`` bool, or None if none: lost markers.

    NaN in a column the pose's block measures; allowed only in the position
    columns of a mechanism's measured points (:func:`marker_groups`), of an
    explicit mechanism (each constraint is its output's measured minus
    computed value: the pose's rows of a lost marker are dropped).
    """
    V = data.V
    if not np.isnan(V).any():
        return None
    names = list(mechanism.output_names)
    miss = np.zeros(V.shape, bool)
    for b in data.parts:
        cols = [j for j, n in enumerate(names) if n not in b.unmeasured]
        miss[b.slice, cols] = np.isnan(V[b.slice][:, cols])
        if b.unmeasured and miss[b.slice].any():
            raise UserError("lost marker readings (empty cells) in self-calibration data (unmeasured "
                            "outputs) are not supported", b.source)
    if not miss.any():
        return None
    allowed = np.zeros(len(names), bool)
    for cols in marker_groups(mechanism):
        allowed[list(cols)] = True
    bad = miss & ~allowed
    if bad.any():
        rows, cols = np.nonzero(bad)
        poses = describe_rows(data.pose[np.unique(rows)])
        raise UserError(f"output {names[cols[0]]!r} is NaN at poses {poses}: only the position of a measured "
                        f"point (a marker) may be missing", data.source)
    if not mechanism.explicit or tuple(mechanism.constraint_names) != tuple(names):
        raise UserError(f"{mechanism.name}: missing marker readings need a mechanism whose constraints are "
                        f"its outputs (measured minus computed)", data.source)
    every = miss[:, allowed].all(axis=1)
    if every.any():
        raise UserError(f"every marker is missing at poses {describe_rows(data.pose[every])}: such a pose "
                        f"measures nothing", data.source)
    return miss


def fill_lost_markers(mechanism, d, data: Measurements) -> Measurements:
    """``data`` with each lost marker's coordinates set to the model's at ``d``: zero residual there.

    For the checks at the start values (domain, gross errors) that evaluate
    the constraints pose by pose; the calibration itself drops the rows
    (:func:`missing_outputs`).
    """
    miss = missing_outputs(mechanism, data)
    if miss is None:
        return data
    V = np.where(miss, 0.0, data.V)
    V = np.where(miss, V - mechanism.f(d, data.S, V), V)       # explicit: f = v - g(d, s)
    return replace(data, V=V)


def blank_lost(miss, f, *jacobians):
    """``f`` and the Jacobians with the rows of lost markers zero (``miss (n, m)`` or None: none).

    For an explicit mechanism (:func:`missing_outputs`): constraint row ``j`` is output ``j``.
    """
    if miss is None:
        return (f, *jacobians)
    return (np.where(miss, 0.0, f), *(np.where(miss[..., None], 0.0, J) for J in jacobians))

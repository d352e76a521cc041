"""Results read back: the calibrated mechanism rebuilt, its parameters, commanding the machine.

:func:`load_results` reads a results directory of ``mechcal run`` (results.nc
and parameters.csv), checks that it can rebuild the model the results belong
to and returns a :class:`LoadedResults` (docs/commands.md):

* the format version (``mechcal_results_format``) must be the one this
  mechcal reads;
* the mechanism must be installed (a registered name) or come with the results
  (a mechanism file's text, whose SHA-256 must match the one recorded);
* the rebuilt model must have the same parameters and reproduce the stored
  residuals at the calibration poses (a plugin whose model changed since the
  run, or an edited file, is refused, not silently used; nothing the file
  lacks or adds skips the check), and the covariance must be one
  (:mod:`mechcal.results.integrity`).

Every refusal is a one-line :class:`~mechcal.errors.UserError`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import tempfile
from pathlib import Path

import numpy as np

from .._version import __version__
from ..core.design import Design
from ..core.named_parameters import Parameter, Parameters
from ..errors import UserError
from ..io.designs import read_input_ranges
from ..io.stored_results import read_stored_results
from ..io.userfiles import read_bytes
from ..io.yamlfile import MAX_BYTES
from ..plugins import load_mechanism, registry
from ..stages.calibration.rebuild import RESULTS_FORMAT
from .commanding import Commander
from .integrity import MODEL_TOLERANCE, check_model, check_values  # noqa: F401  (MODEL_TOLERANCE: public)

__all__ = ["load_results", "LoadedResults", "Parameter", "Parameters"]



class LoadedResults(Commander):
    """A results directory read back (see :func:`load_results`).

    Attributes
    ----------
    mechanism : Mechanism
        The calibrated mechanism: its design's nominal values are the identified ones.
    design : Design
        The design the fit started from (its nominal values are the start values).
    parameters : Parameters
        ``name -> Parameter`` (``.value``, ``.std_error``, ``.unit``, ``.nominal``;
        :mod:`mechcal.core.named_parameters`, as ``Result.parameters``).
    d, d_nominal : ndarray (p,)
        Identified and start values, in the mechanism's units.
    covariance : ndarray (p, p)
    compensation : Compensation or None
        The compensation stage's result, where the pipeline had one.
    stored : StoredResults
        The variables and attributes as read (:mod:`mechcal.io.stored_results`).
    """

    def __init__(self, stored, mechanism, design, parameters, compensation):
        self.stored = stored
        self.mechanism = mechanism
        self.design = design
        self.parameters = parameters
        self.compensation = compensation
        self.d = np.asarray(stored["d"], float)
        self.d_nominal = np.asarray(stored["d_nominal"], float)
        self.covariance = np.asarray(stored["covariance"], float)
        self.calibrated = np.asarray(stored["calibrated"], int) == 1

    @property
    def attrs(self) -> dict:
        """The global attributes of results.nc."""
        return self.stored.attrs

    @functools.cached_property
    def dataset(self):
        """results.nc as an ``xarray.Dataset`` (names in docs/results.md)."""
        return self.stored.dataset()

    @property
    def calibration_inputs(self) -> np.ndarray | None:
        """The calibration poses' inputs ``(n, r)`` (mechanism units), where recorded."""
        return self.stored.variables.get("calibration_inputs")

    @property
    def calibration_outputs(self) -> np.ndarray | None:
        """The calibration poses' outputs ``(n, q)`` (mechanism units), where recorded."""
        return self.stored.variables.get("calibration_outputs")

    def __repr__(self) -> str:
        comp = "" if self.compensation is None else f", compensation {self.compensation.method}"
        return (f"<LoadedResults {self.stored.path}: {self.mechanism.name}, {len(self.parameters)} "
                f"parameters{comp}>")


def load_results(path, *, symbolic=None) -> LoadedResults:
    """Read a results directory (or its results.nc) and rebuild the calibrated mechanism.

    Parameters
    ----------
    path : str or Path
        A results directory written by ``mechcal run`` (or the results.nc in it).
    symbolic : str or Path, optional
        For results of a mechanism file: that file (by default the copy of its
        text the results carry); its SHA-256 must be the one recorded.

    Returns
    -------
    LoadedResults

    Raises
    ------
    UserError
        Not a results file, a format older or newer than this mechcal reads,
        a mechanism that is not installed or not the one of the results, a
        mechanism file whose hash does not match, or a rebuilt model that does
        not reproduce the results.
    """
    stored = read_stored_results(path)
    where = str(stored.path)
    attrs = stored.attrs
    _check_format(attrs, where)
    name = attrs.get("mechanism")
    if not name:
        raise UserError("records no mechanism (attribute 'mechanism')", where)
    design = design_of(attrs, where)
    names = [str(n) for n in stored["parameter"]]
    check_values(stored, len(names), where)
    d = np.asarray(stored["d"], float)
    _check_parameters_csv(stored, names, d)
    mechanism = _build(stored, design, name, symbolic, calibrated=d)
    if list(mechanism.parameter_names) != names:
        raise UserError(f"the mechanism {name!r} built here has the parameters "
                        f"{', '.join(mechanism.parameter_names)}, the results "
                        f"{', '.join(names)}: not the model the results belong to", where)
    check_model(stored, mechanism, d, where)
    se = np.asarray(stored["std_error"], float)
    notes = [str(n) for n in stored["std_error_note"]]
    units = [str(u) for u in stored["unit"]]
    free = np.asarray(stored["calibrated"], int) == 1
    nominal = np.asarray(stored["d_nominal"], float)
    params = Parameters.from_arrays(names, d, se, units, nominal, notes, free)
    return LoadedResults(stored, mechanism, design, params, _compensation(stored))


def _check_format(attrs, where):
    fmt = attrs.get("mechcal_results_format")
    version = attrs.get("mechcal_version", "?")
    if fmt is None:
        raise UserError(f"written by mechcal {version} in an older format (no 'mechcal_results_format': "
                        f"the results do not record their design); run the pipeline again with mechcal "
                        f"{__version__}", where)
    try:
        fmt = int(fmt)
    except (TypeError, ValueError):
        raise UserError(f"'mechcal_results_format' is {fmt!r}, not a format number", where) from None
    if fmt > RESULTS_FORMAT:
        raise UserError(f"results format {fmt} (mechcal {version}) is newer than this mechcal "
                        f"{__version__} reads (format {RESULTS_FORMAT}): update mechcal", where)
    if fmt < RESULTS_FORMAT:
        raise UserError(f"results format {fmt} (mechcal {version}) is older than this mechcal reads "
                        f"(format {RESULTS_FORMAT}): run the pipeline again", where)


def design_of(attrs, where) -> Design:
    """The design the fit started from, as the results record it (attribute ``design``)."""
    if "design" not in attrs:
        raise UserError("records no design (attribute 'design')", where)
    try:
        rec = json.loads(attrs["design"])
        ranges, range_units = read_input_ranges(rec, where)
        return Design(nominal={str(k): float(v) for k, v in rec["nominal"].items()},
                      units=dict(rec["units"]), options=dict(rec["options"]), extras=dict(rec["extras"]),
                      input_ranges=ranges, input_range_units=range_units,
                      source=f"{where}: design")
    except KeyError:
        raise UserError("records no design (attribute 'design')", where) from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise UserError(f"attribute 'design' is not a design record ({exc})", where) from None


def _check_parameters_csv(stored, names, d):
    rows = stored.parameters_csv
    if rows is None:
        return
    where = str(stored.path.parent / "parameters.csv")
    if [r["name"] for r in rows] != names:
        raise UserError(f"lists the parameters {', '.join(r['name'] for r in rows)}, results.nc "
                        f"{', '.join(names)}: the two files are not of one run", where)
    for r, value in zip(rows, d):
        if r["identified"] != value:
            raise UserError(f"{r['name']} = {r['identified']!r}, results.nc has {float(value)!r}: the two "
                            f"files are not of one run", f"{where}: line {r['line']}")


def _build(stored, design, name, symbolic=None, calibrated=None):
    """The mechanism of the results with ``design`` (with the ``calibrated`` values, if given)."""
    attrs, where = stored.attrs, str(stored.path)
    digest = attrs.get("mechanism_file_sha256")
    if digest is None:
        if symbolic is not None:
            raise UserError(f"these results are of the registered mechanism {name!r}, not of a "
                            f"mechanism file", str(symbolic))
        try:
            cls = registry().mechanism(name).cls
        except UserError as exc:
            raise UserError(f"these results are of the mechanism {name!r}, which is not installed "
                            f"here ({exc.bare_message})", where) from None
        try:
            return load_mechanism(name, design=_with_values(design, cls, stored, calibrated))
        except UserError as exc:
            raise UserError(f"the recorded design does not build the mechanism {name!r} "
                            f"({exc.bare_message})", where) from None
    if symbolic is not None:
        text = read_bytes(symbolic, what="mechanism file", limit=MAX_BYTES)
        if hashlib.sha256(text).hexdigest() != digest:
            raise UserError(f"not the mechanism file these results were calibrated with (its SHA-256 "
                            f"differs from the recorded {digest[:12]}...)", str(symbolic))
        return _symbolic(Path(symbolic), design, name, stored, calibrated)
    text = attrs.get("mechanism_file_text")
    if text is None:
        raise UserError("the results are of a mechanism file but do not carry its text: give the "
                        "file (symbolic=FILE)", where)
    if hashlib.sha256(text.encode("utf-8")).hexdigest() != digest:
        raise UserError("the mechanism file's text in the results does not match its recorded SHA-256 "
                        "(changed after the run): not the mechanism the results belong to", where)
    with tempfile.TemporaryDirectory(prefix="mechcal-results-") as tmp:
        path = Path(tmp) / "mechanism.yaml"
        path.write_text(text, encoding="utf-8")
        return _symbolic(path, design, name, stored, calibrated)


def _symbolic(path, design, name, stored, calibrated):
    from ..mechanisms.yaml_mechanism import symbolic_mechanism_class

    cls = symbolic_mechanism_class(path)
    if cls.name != name:
        raise UserError(f"the mechanism file describes {cls.name!r}, the results {name!r}", str(path))
    return load_mechanism(None, _with_values(design, cls, stored, calibrated), symbolic=path)


def _with_values(design, cls, stored, values):
    """``design`` with the identified ``values`` (mechanism units), or as it is."""
    if values is None:
        return design
    names = [str(n) for n in stored["parameter"]]
    return design.with_nominal(dict(zip(names, map(float, values))),
                               units={"length": cls.length_unit, "angle": cls.angle_unit})


def _compensation(stored):
    """The compensation stage's result, where the results have one."""
    if "compensation_method" not in stored.attrs:
        return None
    from ..stages.compensation import from_dataset

    return from_dataset(_DatasetView(stored))


class _DatasetView:
    """What :func:`mechcal.stages.compensation.from_dataset` reads of a dataset: ``attrs`` and
    ``ds[name].values``, served from the arrays read with h5py (no xarray on the command path)."""

    class _Var:
        def __init__(self, values):
            self.values = values

    def __init__(self, stored):
        self.attrs = stored.attrs
        self._stored = stored

    def __getitem__(self, name):
        return self._Var(self._stored[name])

    def __contains__(self, name):
        return name in self._stored

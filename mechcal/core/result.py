"""The result of a calibration: every field documented, the dataset built on demand."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .named_parameters import Parameter, Parameters
from .solver import Iterate, Status
from .uncertainty import NullDirection, analyse, calibrability

#: Builds ``Result.dataset``; provided by the layer that owns the dataset's names
#: (:mod:`mechcal.io.results`), so that the engine imports no I/O.
_dataset_builder: Callable | None = None


def provide_dataset(builder: Callable) -> None:
    """Register the function that turns a :class:`Result` into its ``xarray.Dataset``."""
    global _dataset_builder
    _dataset_builder = builder


@dataclass(frozen=True)
class ValidationResult:
    """Residuals on held-out poses before (nominal ``d``) and after calibration.

    Attributes
    ----------
    residual, residual_nominal : ndarray (n_val, m)
        Measured minus computed, in the validation data's units.
    pose : ndarray (n_val,)
    source, sha256 : str
    source_file : ndarray of str (n_val,) or None
        The file of each pose (with ``pose``, what identifies it).
    """

    residual: np.ndarray
    residual_nominal: np.ndarray
    pose: np.ndarray
    source: str
    sha256: str
    source_file: np.ndarray | None = None

    @staticmethod
    def _stats(r):
        return float(np.sqrt(np.mean(r**2))), float(np.abs(r).max())

    @property
    def before(self):
        """``(rms, max)`` at the nominal design."""
        return self._stats(self.residual_nominal)

    @property
    def after(self):
        """``(rms, max)`` at the calibrated design."""
        return self._stats(self.residual)


@dataclass(frozen=True)
class EstimatedOutputs:
    """The unmeasured outputs of every pose, estimated with the parameters (self-calibration).

    Attributes
    ----------
    names, units : tuple of str
        The mechanism's outputs and their units (the data's).
    value, std_error : ndarray (n, q)
        In the data's units; NaN where the output was measured.  The standard
        error is the pose's own (given ``d``) and that of the parameters
        propagated, in the gauge of the solution.
    """

    names: tuple
    units: tuple
    value: np.ndarray
    std_error: np.ndarray


class Deferred:
    """A result's part computed on first read, once: ``fn(result)`` (:attr:`Result.deferred`).

    ``fn`` gets the result read (for its uncertainty, shared by its copies) and
    binds whatever else it needs, the solution included: a copy made by
    ``dataclasses.replace`` with another ``d`` still reads the part of the fit.
    """

    __slots__ = ("_fn",)

    def __init__(self, fn: Callable):
        self._fn = fn

    def compute(self, result):
        return self._fn(result)


@dataclass(frozen=True, eq=False)
class Result:
    """What :func:`mechcal.calibrate` returns.

    Attributes
    ----------
    mechanism : str
        Registry name of the mechanism.
    parameter_names, parameter_kinds, parameter_units : tuple of str
        All ``p`` parameters, free and fixed, their kinds and their units.
    free : ndarray of bool (p,)
        Which parameters were calibrated.
    d_nominal, d : ndarray (p,)
        The design values (the reference) and the solution.
    d_start : ndarray (p,)
        The start values actually used (``history[0].d``): the design, its
        frames estimated in closed form, or values given (``start`` says which).
    start : Start
        How the start was chosen (``initial``: ``design``, ``auto``, ``given``),
        its cost and the design's (:mod:`mechcal.core.start`).
    selection : CrossValidation or None
        With ``select='cross_validation'``: the held-out error of every candidate
        size of the free set, and the size chosen (:mod:`mechcal.core.model_selection`).
    frames_only : FramesOnly or None
        With validation data and declared frames: the calibrated model's and a
        frames-only fit's whitened RMS on the validation poses.
    history : list of Iterate
        ``d``, linearisation and SVD of every iteration; ``history[0]`` is the start.
    status : Status
        Why the iterations stopped; ``message`` says it in words.
    success : bool
        True if the iterations converged.
    nfev : int
        Linearisations performed (evaluations of ``f`` and ``df/dd`` on all poses).
    rank : int
        Numerical rank of the final scaled Jacobian.
    null_space : tuple of NullDirection
        Parameter combinations the data do not determine (empty at full rank).
    std_error : ndarray (p,)
        Standard errors, from ``s² (JᵀJ)⁻¹`` with ``s²`` the residual variance;
        0 for fixed parameters, NaN where not identifiable (see ``std_error_note``).
    std_error_note : tuple of str
        Why a standard error is missing (``""`` where it is given).
    covariance, correlation : ndarray (p, p)
    sigma_hat : float
        Residual standard deviation (whitened units; with ``sigma`` given, about 1).
    dof : int
        Degrees of freedom ``N - rank`` (N equations).
    calibrability : dict
        ``cond(JᵀJ)`` at the solution: ``own_units`` (the parameters' units),
        ``si`` (m and rad) and ``scaled`` (unit-norm columns).

    The uncertainty fields (``std_error`` ... ``dof``, ``null_space``) and
    ``calibrability`` are computed from the final SVD on first access, so
    that :func:`mechcal.calibrate` costs no more than the solve.
    residual : ndarray (n, m)
        Final residuals, measured minus computed, in the data's units.
    pose : ndarray (n,)
        Pose labels of the calibration data.
    constraint_names, constraint_kinds : tuple of str
        Names and kinds (``length``/``angle``) of the ``m`` residual channels.
    length_unit, angle_unit : str
        Units of the data (and of ``residual``).
    weighted : bool
        True if the residuals were whitened by measurement standard deviations.
    identifiability : IdentifiabilityReport or None
        With ``free='identifiable'``: the rank, the kept and fixed parameters
        and the combination each fixed one belongs to.
    validation : ValidationResult or None
    stages : dict
        The outcome of every pipeline stage that ran after the calibration,
        by stage name (e.g. ``"subspace"``).
    subspace : SubspaceOutcome or None
        ``stages["subspace"]``: the weak-subspace stage, where it ran: then
        ``d``, ``residual`` and ``validation`` belong to the selected variant,
        while ``history`` and the uncertainty fields stay those of the plain
        Gauss-Newton solution (``subspace.d_gauss_newton``).
    provenance : dict
        mechcal version, data hashes and sources (and the pipeline's hash when run from one).
    structure : StepSVD or None
        The SVD where the model's exact redundancies are exact -- the design,
        or the design with its frames estimated (``initial: auto``) -- which
        capped the rank (see :mod:`mechcal.core.rank`) and names the null directions.
    verdict : Verdict
        Whether the fit explains its data (:mod:`mechcal.core.verdict`):
        ``verdict.code`` is ``explains``, ``warning`` or ``fails``, with the
        reasons, the robust residual scale and the outlying poses.
    weights : ndarray (n,)
        The poses' weights in the last iteration (1 for least squares; a robust
        loss's IRLS weights otherwise).
    loss : Loss
        The loss and its scale (``loss.name == "linear"``: least squares).
    n_equations : int
        Equations the parameters were fitted to: ``m`` per pose, less one per
        unmeasured output of the pose (0: ``residual.size``).
    gauge : dict or None
        The mechanism's named gauge motions at the nominal design and at the
        solution (:mod:`mechcal.core.gauge`), where it names them.
    outputs : EstimatedOutputs or None
        Self-calibration: every pose's estimated unmeasured outputs and their
        standard errors (computed on first read).
    invariants : Invariants or None
        The gauge-invariant quantities the mechanism names, with standard errors
        (computed on first read).
    design : Design or None
        The mechanism's design (nominal values, units, options) the fit started
        from: what rebuilds the model from saved results.
    accuracy : PredictedAccuracy or None
        The calibrated model's predicted positioning error beside the nominal
        design's (:mod:`mechcal.core.accuracy`); not clearly better than the
        nominal is a warning of the verdict.
    """

    mechanism: str
    parameter_names: tuple
    parameter_kinds: tuple
    parameter_units: tuple
    free: np.ndarray
    d_nominal: np.ndarray
    d: np.ndarray
    history: list
    status: Status
    nfev: int
    rank: int
    residual: np.ndarray
    pose: np.ndarray
    constraint_names: tuple
    constraint_kinds: tuple
    length_unit: str
    angle_unit: str
    weighted: bool = False
    identifiability: object | None = None
    validation: ValidationResult | None = None
    stages: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    structure: object | None = None
    verdict: object | None = None
    weights: np.ndarray | None = None
    loss: object | None = None
    extra: dict = field(default_factory=dict)
    n_equations: int = 0
    gauge: dict | None = None
    accuracy: object | None = None
    design: object | None = None
    d_start: np.ndarray | None = None
    start: object | None = None
    selection: object | None = None
    frames_only: object | None = None
    #: What is computed on first read (``outputs``, ``invariants``: a :class:`Deferred` until then)
    #: and the uncertainty analysis once made: shared by the copies ``dataclasses.replace`` makes
    #: (the subspace stage's, the verdict's), so that nothing is computed twice.
    deferred: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        if self.d_start is None:
            object.__setattr__(self, "d_start", np.asarray(self.history[0].d, float).copy())

    def __getstate__(self):
        # Pickled (a study's worker, a file): the deferred parts computed now, so that nothing of
        # the solve (the problem, its mechanism's generated code) travels with the result.
        for name, value in list(self.deferred.items()):
            if isinstance(value, Deferred):
                self._get(name)
        return self.__dict__

    def _get(self, name):
        value = self.deferred.get(name)
        if isinstance(value, Deferred):
            value = self.deferred[name] = value.compute(self)
        return value

    @property
    def outputs(self):
        return self._get("outputs")

    @property
    def invariants(self):
        return self._get("invariants")

    @property
    def outlier(self) -> np.ndarray:
        """Outlying poses ``(n,)`` (bool), by the post-fit check of every fit."""
        return self.verdict.outliers

    @property
    def subspace(self):
        return self.stages.get("subspace")

    @property
    def _uncertainty(self):
        # Kept with what it is computed from (compared by identity): a copy with another history or
        # free set makes its own, and the copies that share this fit share one.
        last = self.history[-1]
        n = self.n_equations or self.residual.size
        key = (last.svd, last.lin, self.free, self.structure, self.gauge)
        made = self.deferred.setdefault("uncertainty", [])
        for k, m, value in made:
            if m == n and all(a is b for a, b in zip(k, key)):
                return value
        value = analyse(last.svd, last.lin.rss, n, self.free, self.parameter_names, self.structure,
                        self.gauge)
        made.append((key, n, value))
        return value

    @property
    def null_space(self) -> tuple:
        return self._uncertainty.null_space

    @property
    def std_error(self) -> np.ndarray:
        return self._uncertainty.std_error

    @property
    def std_error_note(self) -> tuple:
        return self._uncertainty.notes

    @property
    def covariance(self) -> np.ndarray:
        return self._uncertainty.covariance

    @property
    def correlation(self) -> np.ndarray:
        return self._uncertainty.correlation

    @property
    def sigma_hat(self) -> float:
        return self._uncertainty.sigma_hat

    @property
    def dof(self) -> int:
        return self._uncertainty.dof

    @functools.cached_property
    def calibrability(self) -> dict:
        kinds = [k for k, f in zip(self.parameter_kinds, self.free) if f]
        units = [u for u, f in zip(self.parameter_units, self.free) if f]
        return calibrability(self.history[-1].svd, kinds, units)

    @property
    def message(self) -> str:
        return self.status.message

    @property
    def success(self) -> bool:
        return Status(self.status).converged

    @property
    def n_iterations(self) -> int:
        return len(self.history) - 1

    @property
    def residual_rms(self) -> np.ndarray:
        """RMS of the residuals at every iterate (data units)."""
        return np.array([it.lin.rms for it in self.history])

    @property
    def residual_max(self) -> np.ndarray:
        """Max |residual| at every iterate (data units)."""
        return np.array([it.lin.max_abs for it in self.history])

    @property
    def singular_values(self) -> np.ndarray:
        """``(iterations, pf)``: singular values of the scaled ``JᵀJ`` (``sigma**2``)."""
        return np.array([it.svd.sigma**2 for it in self.history])

    @property
    def singular_values_raw(self) -> np.ndarray:
        """``(iterations, pf)``: singular values of ``JᵀJ`` in the parameters' own units."""
        return np.array([it.svd.sigma_raw**2 for it in self.history])

    @property
    def d_history(self) -> np.ndarray:
        return np.array([it.d for it in self.history])

    def parameter_table(self):
        """Rows ``(name, nominal, identified, change, std_error, unit, note)``."""
        why = {} if self.identifiability is None else {
            f.name: f"fixed: not identifiable, {f.acts_as}" for f in self.identifiability.details}
        return [(n, self.d_nominal[j], self.d[j], self.d[j] - self.d_nominal[j], self.std_error[j],
                 self.parameter_units[j], why.get(n, self.std_error_note[j]))
                for j, n in enumerate(self.parameter_names)]

    @property
    def parameters(self) -> Parameters:
        """Name → value ± standard error (:class:`~mechcal.core.named_parameters.Parameters`):
        ``result.parameters["l3"]`` prints ``l3 = 1200.5897 ± 0.040 mm``."""
        return Parameters(Parameter(n, float(v), float(se), u, float(nom), note, bool(f))
                          for (n, nom, v, _, se, u, note), f in zip(self.parameter_table(), self.free))

    @functools.cached_property
    def dataset(self):
        """The result as an :class:`xarray.Dataset` (names documented in docs/results.md)."""
        if _dataset_builder is None:  # pragma: no cover - importing mechcal provides it
            raise RuntimeError("the results dataset is built by mechcal.io.results: import mechcal")
        return _dataset_builder(self)


__all__ = ["Result", "Deferred", "ValidationResult", "Iterate", "NullDirection", "Status", "Parameter",
           "Parameters"]

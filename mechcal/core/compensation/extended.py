"""The extended model: per-axis error functions added to a mechanism as parameters.

A mechanism plugin declares the *axes* on which errors of the kind "a guide
is not straight, a drive not exact" act (:class:`ErrorAxis`): the measured
input that is the coordinate along the axis, where the lateral deviation of
that axis enters the model, and whether its drive may have a periodic error.
From them :class:`ExtendedMechanism` builds a mechanism whose parameters are
the base's dimensions followed by the coefficients of error functions of the
inputs:

* straightness of an axis: ``delta(s) = sum_k c_k P_k(u)``, Legendre
  polynomials of degrees ``first_degree .. order`` in ``u = 2 (s - lo) /
  (hi - lo) - 1`` over the axis' travel ``[lo, hi]`` (the degrees below
  ``first_degree``, an offset and a tilt of the guide, are dimensions of any
  model that places its guides: fitting them twice would only cost rank);
  the deviation enters the base model as an *auxiliary input* (an input the
  data never give, zero in the plain model: e.g. the lateral position of a
  carriage) or displaces the outputs along a fixed direction;
* a periodic drive error of known pitch ``p``: ``s_model = s + a sin(2 pi
  s / p) + b cos(2 pi s / p)`` (the encoder reads ``s``).

The constraints are the base's, evaluated at the modified arguments::

    f_ext(d, c; S, V) = f(d, [S + drive(S; c), straightness(S; c)], V - U straightness(S; c))

so every derivative is the chain rule on the base's own Jacobians (exact, no
second derivatives needed).  The coefficients are identified with the
dimensions by the usual Gauss-Newton with the SVD and its rank analysis.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import numpy as np

from ..mechanism import Mechanism


@dataclass(frozen=True)
class ErrorAxis:
    """An axis of a mechanism on which error functions of its input may act.

    Attributes
    ----------
    input : str
        The measured input that is the coordinate along the axis (e.g. ``s12``).
    straightness : str, mapping or None
        Where a lateral deviation of the axis enters the model: the name of an
        auxiliary input of the base mechanism (e.g. ``t12``, the carriage's
        distance from its straight guide), or a mapping ``{output: component}``
        of the output direction it displaces (a Cartesian axis); None: the
        axis has no straightness term.
    drive : bool
        Whether the axis' drive may have a periodic error (added to ``input``).
    travel : (float, float) or None
        The axis' range ``[lo, hi]`` (mechanism units) over which the
        polynomials are defined; None: the range of the calibration data.
    """

    input: str
    straightness: object = None
    drive: bool = True
    travel: tuple | None = None


@dataclass(frozen=True, eq=False)
class ErrorAxes:
    """What a mechanism declares: the base model the error terms act on, and its axes.

    ``base`` has the measured inputs first and then the auxiliary inputs the
    straightness terms name (the plain mechanism itself where there are none):
    a :class:`Mechanism`, or a callable that builds it when first needed (a
    base with generated code costs its generation once; checks need the axes only).
    """

    base: object
    axes: tuple

    @functools.cached_property
    def model(self) -> Mechanism:
        """The base mechanism (built on first use)."""
        return self.base if isinstance(self.base, Mechanism) else self.base()


@dataclass(frozen=True)
class Term:
    """One error function: its coefficients' names, the basis and where it acts."""

    names: tuple
    source: int                 # column of the measured input the function is of
    kind: str                   # "legendre" or "periodic"
    degrees: tuple = ()         # legendre: the degrees
    lo: float = 0.0
    hi: float = 1.0
    pitch: float = 0.0          # periodic
    target_input: int | None = None          # column of the base's inputs it is added to
    direction: np.ndarray | None = field(default=None, repr=False)   # or the output direction (q,)

    def basis(self, s):
        """Values ``(n, K)`` and derivatives ``d/ds`` ``(n, K)`` of the basis functions."""
        if self.kind == "periodic":
            w = 2.0 * np.pi / self.pitch
            a = w * s
            sn, cs = np.sin(a), np.cos(a)
            return np.stack([sn, cs], axis=-1), np.stack([w * cs, -w * sn], axis=-1)
        half = 0.5 * (self.hi - self.lo)
        u = (s - self.lo) / half - 1.0
        top = max(self.degrees)
        P, dP = legendre(u, top)
        cols = list(self.degrees)
        return P[:, cols], dP[:, cols] / half


def legendre(u, degree: int):
    """Legendre polynomials ``P_0 .. P_degree`` at ``u`` and their derivatives, each ``(n, degree + 1)``.

    Bonnet's recursion ``(k + 1) P_{k+1} = (2k + 1) u P_k - k P_{k-1}`` and
    ``P'_{k+1} = P'_{k-1} + (2k + 1) P_k``.
    """
    u = np.asarray(u, float)
    P = np.empty(u.shape + (degree + 1,))
    dP = np.empty_like(P)
    P[..., 0], dP[..., 0] = 1.0, 0.0
    if degree >= 1:
        P[..., 1], dP[..., 1] = u, 1.0
    for k in range(1, degree):
        P[..., k + 1] = ((2 * k + 1) * u * P[..., k] - k * P[..., k - 1]) / (k + 1)
        dP[..., k + 1] = dP[..., k - 1] + (2 * k + 1) * P[..., k]
    return P, dP


#: The lowest straightness degree: 0 and 1 are the guide's position and direction.
FIRST_DEGREE = 2


def build_terms(declared: ErrorAxes, order: int, drive_pitch: float | None, travel: dict) -> tuple:
    """The error terms of ``declared`` up to Legendre degree ``order`` (``< FIRST_DEGREE``: none)
    and with drive terms of ``drive_pitch`` (None: none); ``travel`` maps an input to ``(lo, hi)``."""
    base = declared.model
    terms = []
    for axis in declared.axes:
        j = base.input_names.index(axis.input)
        lo, hi = axis.travel if axis.travel is not None else travel[axis.input]
        if axis.straightness is not None and order >= FIRST_DEGREE:
            degrees = tuple(range(FIRST_DEGREE, order + 1))
            names = tuple(f"straight_{axis.input}_{k}" for k in degrees)
            if isinstance(axis.straightness, str):
                target = dict(target_input=base.input_names.index(axis.straightness))
            else:
                u = np.array([float(axis.straightness.get(n, 0.0)) for n in base.output_names])
                target = dict(direction=u)
            terms.append(Term(names, j, "legendre", degrees, float(lo), float(hi), **target))
        if axis.drive and drive_pitch is not None:
            terms.append(Term((f"drive_{axis.input}_sin", f"drive_{axis.input}_cos"), j, "periodic",
                              pitch=float(drive_pitch), target_input=j))
    return tuple(terms)


class ExtendedMechanism(Mechanism):
    """A base mechanism with error functions of its inputs (see the module docstring).

    Parameters
    ----------
    base : Mechanism
        The model the terms act on: the measured inputs first (the first
        ``len(plain.input_names)``), then auxiliary inputs (zero in the plain model).
    plain : Mechanism
        The mechanism of the data (its inputs are the measured ones); its
        inverse kinematics starts the extended model's.
    terms : sequence of Term
        From :func:`build_terms`.
    """

    vectorized_designs = False

    def __init__(self, base: Mechanism, plain: Mechanism, terms):
        self.base, self.plain, self.terms = base, plain, tuple(terms)
        self.name = f"{plain.name}+errors"
        self.description = f"{plain.name} with per-axis error functions"
        self.length_unit, self.angle_unit = base.length_unit, base.angle_unit
        r = len(plain.input_names)
        if tuple(base.input_names[:r]) != tuple(plain.input_names):
            raise ValueError("the base's first inputs must be the plain mechanism's")
        self.r = r
        kinds = {}
        for t in self.terms:
            kind = (base.input_kinds[t.target_input] if t.target_input is not None else
                    base.output_kinds[int(np.flatnonzero(t.direction)[0])])
            kinds.update((n, kind) for n in t.names)
        self.parameters = {**dict(zip(base.parameter_names, base.parameter_kinds)), **kinds}
        self.inputs = dict(zip(plain.input_names, plain.input_kinds))
        self.outputs = dict(zip(base.output_names, base.output_kinds))
        self.constraints = dict(zip(base.constraint_names, base.constraint_kinds))
        self.explicit = base.explicit
        self.derived_outputs = tuple(plain.derived_outputs)
        self.p_base = len(base.parameter_names)
        nominal = {n: float(v) for n, v in zip(base.parameter_names, base.nominal)}
        nominal.update((n, 0.0) for n in kinds)
        units = {"length": base.length_unit, "angle": base.angle_unit}
        # No manufacturing tolerances for the coefficients: the accuracy check has nothing to
        # compare them with.
        extras = {k: v for k, v in base.design.extras.items() if k != "manufacturing_errors"}
        super().__init__(replace(base.design, nominal=nominal, units=units, extras=extras))
        self._slices = []
        k = self.p_base
        for t in self.terms:
            self._slices.append(slice(k, k + len(t.names)))
            k += len(t.names)

    # ------------------------------------------------------------ the modified arguments
    def _arguments(self, d, S, V):
        """Base parameters, modified inputs and outputs, and per term ``(basis, delta, d delta/ds)``."""
        d = np.asarray(d, float)
        S, V = np.asarray(S, float), np.asarray(V, float)
        n, r_base = S.shape[0], len(self.base.input_names)
        Sb = np.zeros((n, r_base))
        Sb[:, :self.r] = S
        Vb = V.copy()
        parts = []
        for t, sl in zip(self.terms, self._slices):
            B, dB = t.basis(S[:, t.source])
            c = d[sl]
            delta, ddelta = B @ c, dB @ c
            if t.target_input is not None:
                Sb[:, t.target_input] += delta
            else:
                Vb -= delta[:, None] * t.direction
            parts.append((B, delta, ddelta))
        return d[:self.p_base], Sb, Vb, parts

    def evaluate(self, d, S, V):
        db, Sb, Vb, parts = self._arguments(d, S, V)
        f, Jd_b, Js_b, Jv_b = self.base.evaluate(db, Sb, Vb)
        n, m = f.shape
        Jd = np.zeros((n, m, len(self.parameter_names)))
        Jd[:, :, :self.p_base] = Jd_b
        Js = Js_b[:, :, :self.r].copy()
        for t, sl, (B, _, ddelta) in zip(self.terms, self._slices, parts):
            # How the constraints move with the term's delta: an input column, or -Jv u.
            g = Js_b[:, :, t.target_input] if t.target_input is not None else -(Jv_b @ t.direction)
            Jd[:, :, sl] = g[:, :, None] * B[:, None, :]
            Js[:, :, t.source] += g * ddelta[:, None]
        return f, Jd, Js, Jv_b

    def evaluate_f(self, d, S, V):
        db, Sb, Vb, _ = self._arguments(d, S, V)
        return self.base.evaluate_f(db, Sb, Vb)

    def evaluate_f_dd(self, d, S, V):
        f, Jd = self.evaluate(d, S, V)[:2]
        return f, Jd, self.outside_domain(d, S, V)

    def outside_domain(self, d, S, V):
        db, Sb, Vb, _ = self._arguments(d, S, V)
        return self.base.outside_domain(db, Sb, Vb)

    # ------------------------------------------------------------ kinematics
    def capabilities(self) -> dict:
        # Closed-form forward kinematics exactly where the base has them and is explicit.
        out = super().capabilities()
        out["forward_kinematics"] = (self.base.explicit and self.base.supports("forward_kinematics"),
                                     out["forward_kinematics"][1])
        return out

    def forward_kinematics(self, d, S):
        """Explicit base: its forward kinematics at the modified inputs, plus the output terms."""
        if not self.base.explicit:
            return None
        V0 = np.zeros((len(S), len(self.output_names)))
        db, Sb, _, parts = self._arguments(d, S, V0)
        V = self.base.forward(db, Sb)
        for t, (_, delta, _) in zip(self.terms, parts):
            if t.direction is not None:
                V = V + delta[:, None] * t.direction
        return V

    def initial_inputs(self, d, V):
        """The plain model's inverse kinematics with the base dimensions (Newton then adds the terms)."""
        return self.plain.inverse(np.asarray(d, float)[:self.p_base], V)

    def initial_outputs(self, d, S):
        return self.plain.forward(np.asarray(d, float)[:self.p_base], S)


def term_records(terms) -> list:
    """The terms as plain records (JSON in results.nc): what rebuilds them with :func:`terms_of`."""
    out = []
    for t in terms:
        out.append({"names": list(t.names), "source": int(t.source), "kind": t.kind,
                    "degrees": list(t.degrees), "lo": float(t.lo), "hi": float(t.hi), "pitch": float(t.pitch),
                    "target_input": None if t.target_input is None else int(t.target_input),
                    "direction": None if t.direction is None else [float(x) for x in t.direction]})
    return out


def terms_of(records) -> tuple:
    """The :class:`Term` objects of :func:`term_records`' records."""
    return tuple(Term(tuple(r["names"]), int(r["source"]), r["kind"], tuple(int(k) for k in r["degrees"]),
                      float(r["lo"]), float(r["hi"]), float(r["pitch"]), r["target_input"],
                      None if r["direction"] is None else np.asarray(r["direction"], float))
                 for r in records)


def n_coefficients(axes, order: int, drive_pitch) -> int:
    """How many coefficients :func:`build_terms` adds for ``axes`` at ``order`` (without building them)."""
    per_axis = [(max(0, order - FIRST_DEGREE + 1) if a.straightness is not None else 0)
                + (2 if a.drive and drive_pitch is not None else 0) for a in axes]
    return int(sum(per_axis))

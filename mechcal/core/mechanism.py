"""The mechanism contract: what the engine needs from a mechanism plugin.

A mechanism has ``p`` dimensions ``d``, ``r`` input coordinates ``s`` (drive
and joint sensors), ``q`` output coordinates ``v`` (the end-effector pose) and
``m`` constraints per pose ``f(d, s, v) = 0``, evaluated for ``n`` poses at
once: ``S`` is ``(n, r)``, ``V`` is ``(n, q)``.

A mechanism written by hand declares four mappings of name to kind
(``'length'`` or ``'angle'``) and implements one method::

    class Slider(Mechanism):
        name = "slider"
        parameters = {"x0": "length", "y0": "length", "phi": "angle"}
        inputs = {"s": "length"}
        outputs = {"x": "length", "y": "length"}
        # constraints: default the outputs (f = measured - computed outputs)

        def evaluate(self, d, S, V):
            ...
            return f, df_dd, df_dS, df_dV

``d`` is ``(p,)`` or, for a population of designs (the weak-subspace stage,
batched Monte Carlo), ``(P, p)``; every returned array then carries the same
leading axis: ``f (P, n, m)``, ``df/dd (P, n, m, p)`` and so on.  A mechanism
that cannot broadcast over designs sets ``vectorized_designs = False`` and the
engine evaluates the designs one by one.

Everything else has a default and may be overridden where a mechanism can do
better (the symbolic helper overrides all of them):

=========================  =================================================
``evaluate_f``             ``(f, outside)``: constraints only
``evaluate_f_dd``          ``(f, df/dd, outside)``: the solver's hot path
``outside_domain``         boolean mask ``(..., n)`` of poses outside the model's
                           domain (unreachable, other assembly branch), or None;
                           non-finite constraint values count as outside anyway
``forward_kinematics``     closed-form outputs for inputs, or None (Newton on
                           ``df/dV`` from ``initial_outputs``)
``inverse_kinematics``     closed-form inputs for outputs, or None (Newton on
                           ``df/dS`` from ``initial_inputs``)
``evaluate_poses``         ``(f, df/dS, df/dV)``: estimating unmeasured outputs
=========================  =================================================

What a mechanism may do beyond its constraints (gauge directions and
invariants for self-calibration, a workspace sampler, the compensation stage's
error axes, frames, travel limits, its own design format, ...) is declared on
the class with a default (:mod:`mechcal.core.capabilities`): overriding one is
what supports it, ``capabilities()`` lists them, and the engine never looks
one up by name.

The public methods (:meth:`f`, :meth:`derivatives`, :meth:`forward`, ...)
check their arguments, call the implementation and name the poses that leave
the domain (:meth:`poses_outside`).  The engine never imports a concrete mechanism.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Mapping, NamedTuple

import numpy as np

from ..errors import DomainError, UserError, describe_rows
from .capabilities import Capabilities, default_capability
from .common import rows_all
from .declared import ArgumentChecks, _Declared
from .design import Design
from .frames import Frames
from .kinematics import solve_per_pose
from .names import GROUPS, declaration_problems


class Derivatives(NamedTuple):
    """The constraints and their derivatives, named (:meth:`Mechanism.derivatives`)."""

    f: np.ndarray
    df_dd: np.ndarray
    df_ds: np.ndarray
    df_dv: np.ndarray


class Mechanism(Capabilities, ArgumentChecks, ABC):
    """Abstract mechanism (see the module docstring for the contract).

    Class attributes
    ----------------
    name : str
        Registry name, e.g. ``"trijoint_900h"``.
    description : str
        One line for ``mechcal plugins``.
    parameters, inputs, outputs, constraints : mapping of str to str
        Name -> kind (``'length'``/``'angle'``) of ``d``, ``s``, ``v`` and ``f``,
        in order.  Class attributes, or set on the instance in ``__init__``
        before ``Mechanism.__init__`` (when they depend on the design's
        options).  ``constraints`` defaults to ``outputs``.
    length_unit, angle_unit : str
        The units the mechanism computes in (e.g. ``"mm"``, ``"rad"``).
    options_model : type, optional
        A pydantic model of the design's options (read by
        :mod:`mechcal.io.designs`, which fills in the defaults).
    explicit : bool
        True if ``f = v - g(d, s)`` (measured minus computed outputs).
    vectorized_designs : bool
        True if :meth:`evaluate` accepts a population ``d (P, p)``.
    derived_outputs : tuple of str
        Outputs that are readings, not commands (an encoder on a passive joint):
        targets leave them NaN and the machine reads what it reads there.
    frames : Frames or None
        The base-frame parameters and the measured points' parameters
        (:mod:`mechcal.core.frames`); where declared, the solver estimates them
        in closed form before the fit (``solver: {initial: auto}``).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    length_unit: ClassVar[str] = "mm"
    angle_unit: ClassVar[str] = "rad"
    options_model: ClassVar[Any] = None
    explicit: bool = False
    vectorized_designs: ClassVar[bool] = True
    derived_outputs: tuple = ()
    frames: Frames | None = None

    parameters: Mapping[str, str]
    inputs: Mapping[str, str]
    outputs: Mapping[str, str]
    constraints: Mapping[str, str] | None = None

    def __init__(self, design: Design):
        problems = declaration_problems(self.declarations(self))
        if problems:
            raise TypeError(f"{type(self).__name__}: {problems[0]}")
        if self.frames is not None:
            frame_problems = self.frames.check(self)
            if frame_problems:
                raise TypeError(f"{type(self).__name__}: {frame_problems[0]}")
        self.design = design
        self._declared = None
        self._declared = {d.key: d.__get__(self, type(self)) for d in _DECLARED}
        self.nominal = design.values(self.parameter_names, self.parameter_kinds,
                                     self.units_of(self.parameter_kinds))

    # ------------------------------------------------------------------ declarations
    @staticmethod
    def declarations(obj) -> dict:
        """``group -> {name: kind}`` of a mechanism class or instance (groups it declares)."""
        out = {}
        for group, attr in zip(GROUPS, ("parameters", "inputs", "outputs", "constraints")):
            value = getattr(obj, attr, None)
            if attr == "constraints" and value is None:
                value = getattr(obj, "outputs", None)
            if value is not None:
                if not isinstance(value, Mapping):
                    raise TypeError(f"{attr} must be a mapping of name to kind, got "
                                    f"{type(value).__name__}")
                out[group] = dict(value)
        return out

    parameter_names = _Declared("parameters", "names")
    parameter_kinds = _Declared("parameters", "kinds")
    input_names = _Declared("inputs", "names")
    input_kinds = _Declared("inputs", "kinds")
    output_names = _Declared("outputs", "names")
    output_kinds = _Declared("outputs", "kinds")
    constraint_names = _Declared("constraints", "names")
    constraint_kinds = _Declared("constraints", "kinds")

    @classmethod
    def default_design(cls) -> Design:
        """The design used when the user names none."""
        raise UserError(f"mechanism {cls.name!r} has no default design: give one")

    @classmethod
    @default_capability
    def read_design(cls, path, options: Mapping[str, Any]) -> Design | None:
        """A design file in the mechanism's own format, or None: read it as a YAML design file (default).

        A mechanism whose design lives in another format (``urdf``: the robot's
        description) overrides this; every route that reads a design file (a
        pipeline's ``mechanism.design``, ``mechcal.load_mechanism(name,
        design=FILE)``, ``simulate --design``, ``plugins --check NAME --design``)
        asks it first, with the ``options`` as given (not yet checked: the
        returned design's options are merged with them and checked by
        ``options_model``).  Errors are :class:`~mechcal.errors.UserError` naming
        the file (and key or line).
        """
        return None

    @classmethod
    def from_design(cls, design: Design | None = None) -> "Mechanism":
        """Build the mechanism from a :class:`Design` (None: the default design).

        Files and mappings are read by :func:`mechcal.io.designs.load_design`
        (``mechcal.load_mechanism(name, design=FILE)`` does both).
        """
        if design is None:
            design = cls.default_design()
        if not isinstance(design, Design):
            raise TypeError(f"{cls.__name__}.from_design: expected a Design, got "
                            f"{type(design).__name__}; read files and mappings with "
                            f"mechcal.plugin.load_design or mechcal.load_mechanism")
        return cls(design)

    def units_of(self, kinds) -> tuple[str, ...]:
        """The mechanism's unit for each kind in ``kinds``."""
        return tuple(self.length_unit if k == "length" else self.angle_unit for k in kinds)

    @property
    def parameter_units(self) -> tuple[str, ...]:
        return self.units_of(self.parameter_kinds)

    @property
    def shape(self) -> dict:
        """Sizes ``p, r, q, m``."""
        return {"p": len(self.parameter_names), "r": len(self.input_names),
                "q": len(self.output_names), "m": len(self.constraint_names)}

    # ------------------------------------------------------------------ to implement
    @abstractmethod
    def evaluate(self, d, S, V):
        """``f``, ``df/dd``, ``df/dS``, ``df/dV`` for every pose (and design).

        Shapes ``(..., n, m)``, ``(..., n, m, p)``, ``(..., n, m, r)``,
        ``(..., n, m, q)`` where ``...`` is ``()`` for ``d (p,)`` and ``(P,)``
        for a population ``d (P, p)``.
        """

    def evaluate_f(self, d, S, V):
        """``(f, outside)``: the constraints and the domain mask (or None)."""
        return self.evaluate(d, S, V)[0], self.outside_domain(d, S, V)

    def evaluate_f_dd(self, d, S, V):
        """``(f, df/dd, outside)``: what the solver needs per linearisation."""
        f, Jd = self.evaluate(d, S, V)[:2]
        return f, Jd, self.outside_domain(d, S, V)

    def evaluate_poses(self, d, S, V):
        """``(f, df/dS, df/dV)``: what estimating unmeasured outputs per pose needs (no ``df/dd``)."""
        f, _, Js, Jv = self.evaluate(d, S, V)
        return f, Js, Jv

    def outside_domain(self, d, S, V):
        """Boolean mask ``(..., n)`` of poses outside the model's domain, or None."""
        return None

    @default_capability
    def forward_kinematics(self, d, S):
        """Closed-form outputs ``V (n, q)`` for inputs ``S``, or None (then Newton)."""
        return None

    @default_capability
    def inverse_kinematics(self, d, V):
        """Closed-form inputs ``S (n, r)`` for outputs ``V``, or None (then Newton)."""
        return None

    def initial_outputs(self, d, S):
        """Start of Newton's forward kinematics ``(n, q)``, or None."""
        return None

    def initial_inputs(self, d, V):
        """Start of Newton's inverse kinematics ``(n, r)``, or None."""
        return None

    # ------------------------------------------------------------------ engine helpers
    def poses_outside(self, f, outside):
        """Pose mask ``(..., n)`` of the poses outside the model's domain: the mechanism's own mask
        ``outside`` (or None) or'ed with the poses whose constraint values are not finite."""
        bad = ~rows_all(np.isfinite(f))
        return bad if outside is None else (np.asarray(outside, bool) | bad)

    def _f_and_dv(self, d, S, V):
        out = self.evaluate(d, S, V)
        return out[0], out[3]

    def _f_and_ds(self, d, S, V):
        out = self.evaluate(d, S, V)
        return out[0], out[2]

    def _population(self, method, D, S, V):
        """``method`` on a population ``D (P, p)``, broadcast or one design at a time."""
        if self.vectorized_designs:
            return method(D, S, V)
        parts = [method(d, S, V) for d in D]
        return tuple(None if p[0] is None else np.stack(p) for p in zip(*parts))

    # ------------------------------------------------------------------ checks
    def raise_domain(self, bad) -> None:
        """Raise :class:`DomainError` naming the rows of ``bad`` (a pose mask), if any."""
        if bad is not None and np.any(bad):
            rows = np.flatnonzero(bad)
            raise DomainError(
                f"{len(rows)} pose(s) outside the domain of {self.name} "
                f"(unreachable or on another assembly branch): rows {describe_rows(rows)}",
                rows)

    def check_domain(self, d, S, V) -> None:
        """Raise :class:`DomainError` naming the poses outside the model's domain."""
        d, S, V = self._check(d, S, V)
        f, outside = self.evaluate_f(d, S, V)
        self.raise_domain(self.poses_outside(f, outside))

    # ------------------------------------------------------------------ public API
    def f(self, d, S, V) -> np.ndarray:
        """Constraint values ``f(d, s_j, v_j)`` for every pose: ``(n, m)``."""
        d, S, V = self._check(d, S, V)
        f, outside = self.evaluate_f(d, S, V)
        self.raise_domain(self.poses_outside(f, outside))
        return f

    def f_and_df_dd(self, d, S, V):
        """``f`` ``(n, m)`` and ``df/dd`` ``(n, m, p)`` in one call (the solver's hot path)."""
        d, S, V = self._check(d, S, V)
        f, J, outside = self.evaluate_f_dd(d, S, V)
        self.raise_domain(self.poses_outside(f, outside))
        return f, J

    def derivatives(self, d, S, V) -> "Derivatives":
        """``Derivatives(f, df_dd, df_ds, df_dv)``, named, in :meth:`evaluate`'s order: shapes
        ``(n, m)``, ``(n, m, p)``, ``(n, m, r)``, ``(n, m, q)``; poses outside the domain raise."""
        d, S, V = self._check(d, S, V)
        f, Jd, Js, Jv = self.evaluate(d, S, V)
        self.raise_domain(self.poses_outside(f, self.outside_domain(d, S, V)))
        return Derivatives(f, Jd, Js, Jv)

    def jacobians(self, d, S, V):
        """Removed: it returned ``df/dv`` before ``df/ds``, unlike :meth:`evaluate` (a plain tuple whose
        order differs is a swap waiting to happen where both have the same shape)."""
        raise AttributeError(f"{type(self).__name__}.jacobians() is gone: use derivatives(d, S, V) (a named "
                             f"tuple: .f, .df_dd, .df_ds, .df_dv) or evaluate(d, S, V), in that order")

    def df_dd(self, d, S, V):
        """``df/dd``: ``(n, m, p)``."""
        return self.derivatives(d, S, V).df_dd

    def df_dv(self, d, S, V):
        """``df/dv``: ``(n, m, q)``."""
        return self.derivatives(d, S, V).df_dv

    def df_ds(self, d, S, V):
        """``df/ds``: ``(n, m, r)``."""
        return self.derivatives(d, S, V).df_ds

    def f_batch(self, D, S, V):
        """``f (P, n, m)`` for a population of designs ``D (P, p)`` at once, and a mask
        ``(P,)`` of the designs that put some pose outside the model's domain.

        Such designs are flagged, not raised: the caller decides (the subspace
        search scores them as infeasible).
        """
        D = self._check_batch(D)
        f, outside = self._population(self.evaluate_f, D, np.asarray(S, float), np.asarray(V, float))
        return f, self.poses_outside(f, outside).any(axis=-1)

    def f_and_df_dd_batch(self, D, S, V):
        """``f (P, n, m)``, ``df/dd (P, n, m, p)`` and a mask ``(P,)`` of designs that
        put some pose outside the domain, for a population ``D (P, p)``."""
        D = self._check_batch(D)
        f, J, outside = self._population(self.evaluate_f_dd, D, np.asarray(S, float),
                                         np.asarray(V, float))
        return f, J, self.poses_outside(f, outside).any(axis=-1)

    def forward(self, d, S, V0=None) -> np.ndarray:
        """Outputs ``V`` ``(n, q)`` reached with inputs ``S`` (forward kinematics).

        Uses the mechanism's own solution where it has one; otherwise solves
        ``f = 0`` for ``v`` pose by pose with Newton's method on ``df/dv``,
        starting from ``V0`` or the mechanism's initial guess.
        """
        d, S, _ = self._check(d, S)
        V = self.forward_kinematics(d, S)
        if V is not None:
            return V
        return self._newton("forward", lambda V: self._f_and_dv(d, S, V),
                            V0 if V0 is not None else self.initial_outputs(d, S), "V0")

    def inverse(self, d, V, S0=None) -> np.ndarray:
        """Inputs ``S`` ``(n, r)`` that bring the mechanism to outputs ``V`` (inverse kinematics)."""
        d, _, V = self._check(d, None, V)
        S = self.inverse_kinematics(d, V)
        if S is not None:
            return S
        return self._newton("inverse", lambda S: self._f_and_ds(d, S, V),
                            S0 if S0 is not None else self.initial_inputs(d, V), "S0")

    def _newton(self, which, f_and_jac, start, argument):
        """Solve ``f = 0`` pose by pose from ``start`` (the engine's fallback kinematics)."""
        if start is None:
            raise NotImplementedError(f"{self.name}: no {which} kinematics and no initial guess; "
                                      f"pass {argument}")
        return solve_per_pose(f_and_jac, np.array(start, dtype=float),
                              what=f"{which} kinematics of {self.name}")

    def __repr__(self):
        s = self.shape
        return f"<{type(self).__name__} {self.name!r}: p={s['p']}, r={s['r']}, q={s['q']}, m={s['m']}>"


_DECLARED = tuple(v for v in vars(Mechanism).values() if isinstance(v, _Declared))

"""The checks of the plugin contract: classes at registration, mechanisms at first use.

One validator for names (:mod:`mechcal.core.names`) serves every route; the
shape checks evaluate a mechanism on a sample pose, for one design and for a
population of two, and name the array that has the wrong shape.
"""

from __future__ import annotations

import keyword

import numpy as np

from ..core.mechanism import Mechanism
from ..core.names import declaration_problems
from ..core.units import KINDS as UNIT_TABLES
from ..errors import UserError

__all__ = ["PluginError", "check_class", "check_mechanism_names", "first_use", "zero_pose", "shapes",
           "describe"]


class PluginError(UserError):
    """A plugin broke the contract; the message names the plugin, distribution and class.

    A :class:`~mechcal.errors.UserError` (the command line prints one line and
    exits with status 2): the fix is in the plugin, not in mechcal.
    """


def describe(exc: BaseException) -> str:
    """An exception as the text of a message (its own words where it has some)."""
    text = str(exc)
    return text if isinstance(exc, (UserError, TypeError, ValueError)) and text else repr(exc)


def is_name(text) -> bool:
    return isinstance(text, str) and text.isidentifier() and not keyword.iskeyword(text)


def check_class(cls, base) -> None:
    """``cls`` subclasses ``base``, is not abstract and has a valid ``name``; TypeError otherwise."""
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise TypeError(f"not a subclass of {base.__module__}.{base.__qualname__}")
    if getattr(cls, "__abstractmethods__", None):
        raise TypeError(f"abstract: implement {', '.join(sorted(cls.__abstractmethods__))}")
    name = getattr(cls, "name", None)
    if not is_name(name):
        raise TypeError(f"name {name!r} is not a valid identifier")


def check_mechanism_names(obj) -> None:
    """Check the declarations of a mechanism class or instance (TypeError naming the problem).

    Each group (``parameters``, ``inputs``, ``outputs``, ``constraints``) maps
    valid names to the kinds ``'length'`` or ``'angle'``; parameters, inputs
    and outputs share no name (they become the variables of one function) and
    avoid the reserved names; the units are known.  On a class, groups that
    the class leaves to ``__init__`` are skipped (they are checked on the
    instance).
    """
    problems = declaration_problems(Mechanism.declarations(obj))
    if problems:
        raise TypeError(problems[0])
    for unit_attr, kind in (("length_unit", "length"), ("angle_unit", "angle")):
        unit = getattr(obj, unit_attr, None)
        if unit not in UNIT_TABLES[kind]:
            raise TypeError(f"{unit_attr} {unit!r} is not a {kind} unit ({', '.join(UNIT_TABLES[kind])})")


def has_default_design(cls) -> bool:
    own = getattr(cls.default_design, "__func__", None)
    return own is not None and own is not Mechanism.default_design.__func__


def first_use(cls):
    """Build ``cls`` from its default design and check it; the instance, or None.

    A class without a default design (the user must give one) is checked by
    :func:`shapes` on the user's design instead.  A ``default_design()`` that
    raises a UserError says the same (it requires a design).
    """
    if not has_default_design(cls):
        return None
    try:
        design = cls.default_design()
    except UserError:
        return None
    mech = cls(design)
    check_mechanism_names(mech)
    shapes(mech, *zero_pose(mech))
    return mech


def zero_pose(mech):
    """A cheap sample pose: zero inputs; outputs by forward kinematics if explicit, else zero."""
    s = mech.shape
    S = np.zeros((1, s["r"]))
    V = np.zeros((1, s["q"]))
    if mech.explicit:
        try:
            with np.errstate(all="ignore"):
                V = np.asarray(mech.forward(mech.nominal, S), float)
        except Exception:  # forward kinematics undefined there: shapes need no real pose
            V = np.zeros((1, s["q"]))
        if V.shape != (1, s["q"]):
            raise TypeError(f"forward() returned shape {V.shape}, expected (1, {s['q']})")
    return S, V


def _expect(label, arr, shape, sizes):
    arr = np.asarray(arr)
    if arr.shape != shape:
        raise TypeError(f"{label} has shape {arr.shape}, expected {shape} ({sizes})")
    if not np.issubdtype(arr.dtype, np.number):
        raise TypeError(f"{label} has dtype {arr.dtype}, expected numbers")


def shapes(mech, S, V) -> None:
    """Evaluate ``mech`` at its nominal design on poses ``S, V`` and check every shape (TypeError)."""
    s = mech.shape
    p, r, q, m = s["p"], s["r"], s["q"], s["m"]
    nominal = np.asarray(mech.nominal)
    if nominal.shape != (p,) or not np.isfinite(nominal).all():
        raise TypeError(f"nominal design has shape {nominal.shape}, expected ({p},) finite values")
    n = S.shape[0]
    sizes = f"n={n} poses, m={m} constraints, p={p}, q={q}, r={r}"
    out = mech.evaluate(mech.nominal, S, V)
    if not isinstance(out, (tuple, list)) or len(out) != 4:
        raise TypeError("evaluate must return (f, df/dd, df/dS, df/dV)")
    for label, arr, shape in (("f", out[0], (n, m)), ("df/dd", out[1], (n, m, p)),
                              ("df/ds", out[2], (n, m, r)), ("df/dv", out[3], (n, m, q))):
        _expect(label, arr, shape, sizes)
    f, outside = mech.evaluate_f(mech.nominal, S, V)
    _expect("evaluate_f: f", f, (n, m), sizes)
    f2, J2, outside2 = mech.evaluate_f_dd(mech.nominal, S, V)
    _expect("evaluate_f_dd: f", f2, (n, m), sizes)
    _expect("evaluate_f_dd: df/dd", J2, (n, m, p), sizes)
    for label, mask in (("evaluate_f", outside), ("evaluate_f_dd", outside2)):
        if mask is not None and np.shape(mask) != (n,):
            raise TypeError(f"{label}: the domain mask has shape {np.shape(mask)}, expected ({n},)")
    # A population of two designs: the leading axis of the contract.
    D = np.stack([mech.nominal, mech.nominal])
    fb, Jb, _ = mech.f_and_df_dd_batch(D, S, V)
    _expect("evaluate_f_dd for a population of 2 designs: f", fb, (2, n, m), sizes)
    _expect("evaluate_f_dd for a population of 2 designs: df/dd", Jb, (2, n, m, p), sizes)

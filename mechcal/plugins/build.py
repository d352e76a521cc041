"""Building mechanisms: by registered name or from a mechanism file, checked before use."""

from __future__ import annotations

import numpy as np

from ..errors import UserError
from ..io.designs import check_input_ranges, check_options, load_design
from ..mechanisms.yaml_mechanism import symbolic_mechanism_class
from .contract import PluginError, check_mechanism_names, describe, shapes, zero_pose
from .registry import class_path, registry


def build_mechanism(name: str, design=None, options=None):
    """The mechanism ``name`` built from ``design`` (None: its default) with ``options``.

    What :func:`mechcal.load_mechanism` does, with every failure that is the
    plugin's fault reported as a :class:`PluginError` naming the plugin,
    distribution and class (a bad design file stays a plain UserError).
    """
    reg = registry()
    info = reg.mechanism(name)
    cls = info.cls
    options = dict(options or {})
    mech = reg.take_default_instance(name) if design is None and not options else None
    if mech is None:
        base = cls.default_design() if design is None else load_design(design, cls, options)
        base = check_options(cls, base, options)
        try:
            mech = cls(base)
            check_mechanism_names(mech)
        except UserError:
            raise
        except Exception as exc:
            raise PluginError(f"{info.where}: building {name!r} failed: {describe(exc)}") from exc
    check_input_ranges(mech)
    check_shapes(mech)
    return mech


def load_mechanism(name: str | None = None, design=None, *, symbolic=None, **options):
    """A registered mechanism, or one written in YAML, with a design (see :func:`mechcal.load_mechanism`)."""
    if (name is None) == (symbolic is None):
        raise UserError("give a registered mechanism name or symbolic=<mechanism file>, "
                        + ("not both" if name is not None else "neither is given"))
    if symbolic is None:
        # Built and checked by the registry: a plugin's fault is named as such.
        return build_mechanism(name, design, options)
    cls = symbolic_mechanism_class(symbolic)
    base = cls.default_design() if design is None else load_design(design, cls)
    mech = cls(check_options(cls, base, options))
    check_input_ranges(mech)
    check_shapes(mech)
    return mech


def check_shapes(mech, S=None, V=None):
    """Evaluate ``mech`` at its nominal design on a sample pose and check every shape.

    The sample pose is ``S`` (default zero inputs) and ``V`` (default: the
    forward kinematics of an explicit mechanism, else zero outputs); shapes
    need no real pose.

    Raises
    ------
    PluginError
        A function returned an array of the wrong shape, or raised; the message
        names the plugin, distribution and class when the class is registered.
    """
    try:
        if S is None and V is None:
            S, V = zero_pose(mech)
        else:
            S = np.atleast_2d(np.asarray(S, float))
            V = mech.forward(mech.nominal, S) if V is None else np.atleast_2d(np.asarray(V, float))
        shapes(mech, S, V)
    except Exception as exc:
        raise PluginError(f"{_where_of(type(mech))}: {describe(exc)}") from exc


def _where_of(cls) -> str:
    if registry.cache_info().currsize:          # never discover plugins just to name one
        info = registry().info_of(cls)
        if info is not None:
            return info.where
    return f"mechanism class {class_path(cls)}"

"""Plugin discovery, the registry of mechanisms, objectives and optimizers, and the checks.

Discovery runs once per process (cached): mechcal's own plugins, then every
entry point in the group ``mechcal`` unless ``MECHCAL_DISABLE_PLUGIN_AUTOLOAD``
is set.  A plugin that fails to import or to register becomes a
:class:`~mechcal.errors.PluginWarning` naming it; the others still load.

What is checked, and when (the contract is :mod:`mechcal.hookspecs`):

at registration (every process that touches the registry; cheap: no mechanism is built)
    each hook returns a list of classes; each class subclasses the base class of
    its kind and has a unique, valid ``name``; a mechanism's names and kinds, where
    the class declares them, are valid identifiers, unique, and of the known kinds.
    A class that fails is not registered: a PluginWarning names the plugin, its
    distribution and version, the class, and what is wrong.
at first use of a mechanism (:func:`mechanism_class`, so ``mechcal.load_mechanism``)
    the mechanism is built from its default design, its names are checked again
    (they may be set in ``__init__``) and :func:`check_shapes` evaluates it on a
    sample pose.  A failure rejects it for the rest of the process: a PluginWarning
    and a :class:`PluginError` name the plugin, distribution and class.  Building a
    symbolic mechanism may generate code (seconds, once per cache), so this is done
    only for the mechanism that is used, never for every installed plugin at import.
``mechcal plugins --check NAME`` (:func:`check_plugin`)
    the first-use checks, then the Jacobians against central finite differences on
    a few sample poses at the default design, the constraints at those poses, and
    the agreement of the single-design, combined and population evaluations.
"""

from __future__ import annotations

import functools
import importlib
import keyword
import os
import re
import sys
import warnings
from dataclasses import dataclass
from importlib.metadata import entry_points

import numpy as np
import pluggy

from . import hookspecs
from .errors import PluginWarning, UserError

#: mechcal's own plugin modules (as in pyproject.toml), registered by entry point when
#: installed; the modules themselves where the installed metadata predates an entry.
BUILTIN_PLUGINS = {
    "trijoint_900h": "mechcal.mechanisms.trijoint_900h",
    "serial_mdh": "mechcal.mechanisms.serial_mdh",
    "hexapod": "mechcal.mechanisms.hexapod",
    "objectives": "mechcal.objectives.builtin",
    "optimizers": "mechcal.optimizers.builtin",
}
DISABLE_ENV = hookspecs.DISABLE_ENV
_FALSE = ("", "0", "false", "no", "off")

#: kind -> (hook name, module of the base class, base class name).
KINDS = {
    "mechanism": ("mechcal_mechanisms", "mechcal.core.mechanism", "Mechanism"),
    "objective": ("mechcal_objectives", "mechcal.core.objective", "Objective"),
    "optimizer": ("mechcal_optimizers", "mechcal.core.optimizer", "Optimizer"),
}
#: The kinds of quantity a mechanism's parameters, channels and constraints may have.
QUANTITY_KINDS = ("length", "angle")
_GROUPS = ("parameter", "input", "output", "constraint")
#: Names the symbolic helper's generated code uses itself: a parameter, input or
#: output of a SymbolicMechanism must not be called so (nor ``_c<digits>``).
SYMBOLIC_RESERVED = frozenset({"d", "S", "V", "shape", "numpy", "f", "J", "Jd", "Jv", "Js",
                               "dom", "values"})
_CSE = re.compile(r"^_c\d+$")

#: Finite-difference check: relative step, and the largest relative error that passes.


class PluginError(UserError):
    """A plugin broke the contract; the message names the plugin, distribution and class.

    A :class:`~mechcal.errors.UserError` (the command line prints one line and
    exits with status 2): the fix is in the plugin, not in mechcal.
    """


@dataclass(frozen=True)
class PluginInfo:
    """A registered mechanism, objective or optimizer: its class and where it came from."""

    name: str
    kind: str
    cls: type
    plugin: str
    distribution: str
    version: str

    @property
    def class_path(self) -> str:
        return _class_path(self.cls)

    @property
    def builtin(self) -> bool:
        return self.distribution == "mechcal"

    @property
    def where(self) -> str:
        """``plugin 'p' (distribution d 1.0), class module.Class``: for messages."""
        return _where(self.plugin, self.distribution, self.version, self.cls)


def _class_path(cls) -> str:
    return f"{getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', repr(cls))}"


def _where(plugin, dist, version, cls=None) -> str:
    text = f"plugin {plugin!r} (distribution {dist} {version})"
    return text if cls is None else f"{text}, class {_class_path(cls)}"


class Registry:
    """Mechanisms, objectives and optimizers registered by the loaded plugins.

    Attributes
    ----------
    by_kind : dict
        ``kind -> {name: PluginInfo}`` of what is registered.
    rejected : dict
        ``kind -> {name: (PluginInfo or None, reason)}`` of what a check turned away.
    failures : list of str
        Every problem reported as a PluginWarning, in order.
    autoload : bool
        False if ``MECHCAL_DISABLE_PLUGIN_AUTOLOAD`` kept third-party plugins out.
    """

    def __init__(self, pm: pluggy.PluginManager):
        self.pm = pm
        self.by_kind: dict[str, dict[str, PluginInfo]] = {kind: {} for kind in KINDS}
        self.rejected: dict[str, dict[str, tuple]] = {kind: {} for kind in KINDS}
        self.failures: list[str] = []
        self.autoload = True
        self._checked: set[tuple[str, str]] = set()
        self._default_instance: dict[str, object] = {}

    @property
    def mechanisms(self) -> dict[str, PluginInfo]:
        return self.by_kind["mechanism"]

    def warn(self, message: str) -> None:
        self.failures.append(message)
        warnings.warn(message, PluginWarning, stacklevel=3)

    # ------------------------------------------------------------------ registration
    def add(self, plugin_name, dist, version):
        """Register what the plugin ``plugin_name`` returns from each hook."""
        plugin = self.pm.get_plugin(plugin_name)
        where = _where(plugin_name, dist, version)
        callers = self.pm.get_hookcallers(plugin) or []
        unknown = sorted(c.name for c in callers if not c.has_spec())
        if unknown:
            known = ", ".join(h for h, _, _ in KINDS.values())
            self.warn(f"{where}: implements unknown hook(s) {', '.join(unknown)} (ignored; the "
                      f"hooks are {known})")
        implemented = {c.name for c in callers if c.has_spec()}
        if not implemented:
            unmarked = [h for h, _, _ in KINDS.values() if callable(getattr(plugin, h, None))]
            hint = (f"; {', '.join(unmarked)} lacks the @mechcal.hookimpl marker" if unmarked else "")
            self.warn(f"{where}: implements no mechcal hook{hint}")
            return
        for kind, (hook, module, base) in KINDS.items():
            if hook not in implemented:
                continue
            impls = [i for i in getattr(self.pm.hook, hook).get_hookimpls() if i.plugin is plugin]
            base_cls = getattr(importlib.import_module(module), base)
            for impl in impls:
                try:
                    classes = impl.function()
                except Exception as exc:
                    self.warn(f"{where}: {hook}() raised {exc!r}; nothing of it is registered")
                    continue
                if not isinstance(classes, (list, tuple)):
                    self.warn(f"{where}: {hook}() must return a list of classes, got "
                              f"{type(classes).__name__}; nothing of it is registered")
                    continue
                for cls in classes:
                    self._add_class(kind, cls, base_cls, plugin_name, dist, version)

    def _add_class(self, kind, cls, base_cls, plugin_name, dist, version):
        where = _where(plugin_name, dist, version, cls)
        name = getattr(cls, "name", None)
        try:
            _check_class(cls, base_cls)
            if kind == "mechanism":
                check_mechanism_names(cls)
        except Exception as exc:
            self.warn(f"{where}: {kind} not registered: {exc}")
            if isinstance(name, str) and name not in self.by_kind[kind]:
                self.rejected[kind][name] = (None, f"{where}: {exc}")
            return
        table = self.by_kind[kind]
        if name in table:
            old = table[name]
            self.warn(f"{where}: {kind} name {name!r} is already registered by {old.where}; "
                      f"keeping the first")
            return
        self.rejected[kind].pop(name, None)
        table[name] = PluginInfo(name, kind, cls, plugin_name, dist, version)

    # ------------------------------------------------------------------ look-up
    def get(self, kind: str, name: str) -> PluginInfo:
        """The registered ``kind`` called ``name``; an unknown name lists the known ones."""
        table = self.by_kind[kind]
        if isinstance(name, str) and name in table:
            return table[name]
        if isinstance(name, str) and name in self.rejected[kind]:
            raise PluginError(f"{kind} {name!r} is not available: {self.rejected[kind][name][1]}")
        known = ", ".join(sorted(table)) or "none"
        raise UserError(f"unknown {kind} {name!r} (known: {known})")

    def mechanism(self, name: str) -> PluginInfo:
        """The mechanism ``name``, checked on first use (see the module docstring)."""
        info = self.get("mechanism", name)
        if ("mechanism", name) not in self._checked:
            try:
                mech = _first_use(info.cls)
            except Exception as exc:
                raise self.reject(info, exc) from exc
            self._checked.add(("mechanism", name))
            if mech is not None:
                self._default_instance[name] = mech
        return info

    def reject(self, info: PluginInfo, exc: BaseException) -> PluginError:
        """Turn ``info`` away for the rest of the process (with a warning); the error to raise."""
        message = f"{info.where}: {info.kind} {info.name!r} rejected: {_describe(exc)}"
        self.by_kind[info.kind].pop(info.name, None)
        self.rejected[info.kind][info.name] = (info, message)
        self.warn(message)
        return PluginError(message)

    def info_of(self, cls) -> PluginInfo | None:
        """The registration of class ``cls`` (also a rejected one), or None."""
        for kind in KINDS:
            for info in self.by_kind[kind].values():
                if info.cls is cls:
                    return info
            for info, _ in self.rejected[kind].values():
                if info is not None and info.cls is cls:
                    return info
        return None

    def take_default_instance(self, name):
        """The mechanism built from its default design by the first-use check, once."""
        return self._default_instance.pop(name, None)


def _describe(exc: BaseException) -> str:
    text = str(exc)
    return text if isinstance(exc, (UserError, TypeError, ValueError)) and text else repr(exc)


def _check_class(cls, base):
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise TypeError(f"not a subclass of {base.__module__}.{base.__qualname__}")
    if getattr(cls, "__abstractmethods__", None):
        raise TypeError(f"abstract: implement {', '.join(sorted(cls.__abstractmethods__))}")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not _is_name(name):
        raise TypeError(f"name {name!r} is not a valid identifier")


def _is_name(text) -> bool:
    return isinstance(text, str) and text.isidentifier() and not keyword.iskeyword(text)


# --------------------------------------------------------------------------- mechanism checks
def check_mechanism_names(obj) -> None:
    """Check the names and kinds of a mechanism class or instance.

    Each group (parameters, inputs, outputs, constraints) has as many kinds as
    names; names are valid Python identifiers (no keywords), unique within the
    group, and parameters, inputs and outputs share no name (they become the
    variables of one function); kinds are ``'length'`` or ``'angle'``.  A
    :class:`~mechcal.mechanisms.symbolic.SymbolicMechanism` must not use the
    names its generated code uses itself.  On a class, groups that the class
    leaves to ``__init__`` are skipped (they are checked on the instance).

    Raises
    ------
    TypeError
        Naming the group and the offending name.
    """
    symbolic = _is_symbolic(obj if isinstance(obj, type) else type(obj))
    seen = {}
    for group in _GROUPS:
        names = getattr(obj, f"{group}_names", None)
        kinds = getattr(obj, f"{group}_kinds", None)
        if names is None and kinds is None and isinstance(obj, type):
            continue
        if not isinstance(names, (tuple, list)) or not isinstance(kinds, (tuple, list)):
            raise TypeError(f"{group}_names and {group}_kinds must be tuples of str")
        if len(names) != len(kinds):
            raise TypeError(f"{len(names)} {group}_names but {len(kinds)} {group}_kinds")
        for n in names:
            if not _is_name(n):
                raise TypeError(f"{group} name {n!r} is not a valid identifier")
            if symbolic and group != "constraint" and (n in SYMBOLIC_RESERVED or _CSE.match(n)):
                raise TypeError(f"{group} name {n!r} is reserved by the symbolic helper's "
                                f"generated code (reserved: {', '.join(sorted(SYMBOLIC_RESERVED))}, "
                                f"_c<digits>)")
        dup = sorted({n for n in names if list(names).count(n) > 1})
        if dup:
            raise TypeError(f"duplicate {group} name {dup[0]!r}")
        bad = [k for k in kinds if k not in QUANTITY_KINDS]
        if bad:
            raise TypeError(f"{group} kind {bad[0]!r} is not one of {', '.join(QUANTITY_KINDS)}")
        if group != "constraint":
            for n in names:
                if n in seen:
                    raise TypeError(f"{group} name {n!r} is also a {seen[n]} name")
                seen[n] = group
    from .core.units import KINDS as UNIT_TABLES

    for unit_attr, kind in (("length_unit", "length"), ("angle_unit", "angle")):
        unit = getattr(obj, unit_attr, None)
        if unit not in UNIT_TABLES[kind]:
            raise TypeError(f"{unit_attr} {unit!r} is not a {kind} unit "
                            f"({', '.join(UNIT_TABLES[kind])})")


def _is_symbolic(cls) -> bool:
    # Only a subclass can have imported the helper: no import needed to tell.
    module = sys.modules.get("mechcal.mechanisms.symbolic")
    return module is not None and isinstance(cls, type) and issubclass(cls, module.SymbolicMechanism)


def _has_default_design(cls) -> bool:
    from .core.mechanism import Mechanism

    own = getattr(cls.default_design, "__func__", None)
    return own is not None and own is not Mechanism.default_design.__func__


def _first_use(cls):
    """Build ``cls`` from its default design and check it; the instance, or None.

    A class without a default design (the user must give one) is checked by
    :func:`check_shapes` on the user's design instead.  A ``default_design()``
    that raises a UserError says the same (it requires a design).
    """
    if not _has_default_design(cls):
        return None
    try:
        design = cls.default_design()
    except UserError:
        return None
    mech = cls(design)
    check_mechanism_names(mech)
    _shapes(mech, *_zero_pose(mech))
    return mech


def _zero_pose(mech):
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


def _shapes(mech, S, V):
    s = mech.shape
    p, r, q, m = s["p"], s["r"], s["q"], s["m"]
    nominal = np.asarray(mech.nominal)
    if nominal.shape != (p,) or not np.isfinite(nominal).all():
        raise TypeError(f"nominal design has shape {nominal.shape}, expected ({p},) finite values")
    n = S.shape[0]
    out = mech._jacobians(mech.nominal, S, V)
    if not isinstance(out, (tuple, list)) or len(out) != 4:
        raise TypeError("_jacobians must return (f, df/dd, df/dv, df/ds)")
    for label, arr, shape in (("f", out[0], (n, m)), ("df/dd", out[1], (n, m, p)),
                              ("df/dv", out[2], (n, m, q)), ("df/ds", out[3], (n, m, r))):
        arr = np.asarray(arr)
        if arr.shape != shape:
            raise TypeError(f"{label} has shape {arr.shape}, expected {shape} "
                            f"(n={n} poses, m={m} constraints, p={p}, q={q}, r={r})")
        if not np.issubdtype(arr.dtype, np.number):
            raise TypeError(f"{label} has dtype {arr.dtype}, expected numbers")
    f2, J2 = mech._f_and_df_dd(mech.nominal, S, V)
    if np.shape(f2) != (n, m) or np.shape(J2) != (n, m, p):
        raise TypeError(f"_f_and_df_dd returned shapes {np.shape(f2)}, {np.shape(J2)}, "
                        f"expected {(n, m)}, {(n, m, p)}")
    if np.shape(mech._f(mech.nominal, S, V)) != (n, m):
        raise TypeError(f"_f returned shape {np.shape(mech._f(mech.nominal, S, V))}, expected {(n, m)}")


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
            S, V = _zero_pose(mech)
        else:
            S = np.atleast_2d(np.asarray(S, float))
            V = mech.forward(mech.nominal, S) if V is None else np.atleast_2d(np.asarray(V, float))
        _shapes(mech, S, V)
    except Exception as exc:
        raise PluginError(f"{_where_of(type(mech))}: {_describe(exc)}") from exc


def _where_of(cls) -> str:
    if registry.cache_info().currsize:          # never discover plugins just to name one
        info = registry().info_of(cls)
        if info is not None:
            return info.where
    return f"mechanism class {_class_path(cls)}"


# --------------------------------------------------------------------------- discovery
@functools.cache
def registry() -> Registry:
    """Discover and register all plugins (once per process)."""
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    reg = Registry(pm)
    from . import __version__

    eps = list(entry_points(group=hookspecs.ENTRY_POINT_GROUP))
    own = {ep.name: ep for ep in eps if _dist_name(ep) == "mechcal"}
    for name, modname in BUILTIN_PLUGINS.items():
        # Registered through the entry point when mechcal is installed; the
        # fallback keeps a plain source checkout working too.
        target = own[name] if name in own else modname
        _register(pm, reg, name, target, "mechcal", __version__)
    # An installed mechcal may declare plugins that this list does not know yet.
    for name, ep in own.items():
        if name not in BUILTIN_PLUGINS:
            _register(pm, reg, name, ep, "mechcal", __version__)
    reg.autoload = os.environ.get(DISABLE_ENV, "").strip().lower() in _FALSE
    if reg.autoload:
        for ep in eps:
            dist = _dist_name(ep)
            if dist == "mechcal":
                continue
            version = getattr(getattr(ep, "dist", None), "version", None) or "?"
            _register(pm, reg, ep.name, ep, dist, version)
    return reg


def _register(pm, reg, name, target, dist, version):
    where = _where(name, dist, version)
    try:
        module = target.load() if hasattr(target, "load") else importlib.import_module(target)
    except Exception as exc:
        value = getattr(target, "value", target)
        reg.warn(f"{where} failed to load ({value}): {exc!r}; the other plugins are loaded")
        return
    if pm.get_plugin(name) is not None or pm.is_registered(module):
        reg.warn(f"{where}: a plugin of this name or module is already registered; keeping the first")
        return
    try:
        pm.register(module, name=name)
    except Exception as exc:
        reg.warn(f"{where} rejected: {exc}")
        return
    reg.add(name, dist, version)


def _dist_name(ep) -> str:
    dist = getattr(ep, "dist", None)
    return getattr(dist, "name", None) or "?"


def mechanism_class(name: str) -> type:
    """The registered mechanism class called ``name`` (checked on first use)."""
    return registry().mechanism(name).cls


def objective_class(name: str) -> type:
    """The registered objective (error norm) class called ``name``."""
    return registry().get("objective", name).cls


def optimizer_class(name: str) -> type:
    """The registered optimizer class called ``name``."""
    return registry().get("optimizer", name).cls


def build_mechanism(name: str, design=None, options=None):
    """The mechanism ``name`` built from ``design`` (None: its default) with ``options``.

    What :func:`mechcal.load_mechanism` does, with every failure that is the
    plugin's fault reported as a :class:`PluginError` naming the plugin,
    distribution and class (a bad design file stays a plain UserError).
    """
    from dataclasses import replace

    reg = registry()
    info = reg.mechanism(name)
    cls = info.cls
    options = dict(options or {})
    unknown = [k for k in options if k not in cls.option_names]
    if unknown:
        raise UserError(f"unknown option {unknown[0]!r} for {name} "
                        f"(options: {', '.join(cls.option_names) or 'none'})")
    mech = reg.take_default_instance(name) if design is None and not options else None
    if mech is None:
        try:
            mech = cls.from_design(design)
            if options:
                mech = cls(replace(mech.design, options={**mech.design.options, **options}))
            check_mechanism_names(mech)
        except UserError:
            raise
        except Exception as exc:
            raise PluginError(f"{info.where}: building {name!r} failed: {_describe(exc)}") from exc
    check_shapes(mech)
    return mech



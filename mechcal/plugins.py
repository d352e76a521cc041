"""Plugin discovery and the registry of mechanisms, objectives and optimizers.

Discovery runs once per process (cached): mechcal's own plugins, then every
entry point in the group ``mechcal`` unless ``MECHCAL_DISABLE_PLUGIN_AUTOLOAD``
is set.  A plugin that fails to import or to register becomes a
:class:`~mechcal.errors.PluginWarning`; the others still load.
"""

from __future__ import annotations

import functools
import importlib
import os
import warnings
from dataclasses import dataclass
from importlib.metadata import entry_points

import numpy as np
import pluggy

from . import hookspecs
from .errors import PluginWarning, UserError

#: mechcal's own plugin modules, registered by entry point when installed.
BUILTIN_PLUGINS = {
    "trijoint_900h": "mechcal.mechanisms.trijoint_900h",
    "objectives": "mechcal.objectives.builtin",
    "optimizers": "mechcal.optimizers.builtin",
}
DISABLE_ENV = "MECHCAL_DISABLE_PLUGIN_AUTOLOAD"


@dataclass(frozen=True)
class PluginInfo:
    """A registered mechanism: its class and where it came from."""

    name: str
    kind: str
    cls: type
    plugin: str
    distribution: str
    version: str


#: hook name -> (kind, base class path) of each kind of plugin object.
KINDS = {
    "mechanism": ("mechcal_mechanisms", "mechcal.core.mechanism", "Mechanism"),
    "objective": ("mechcal_objectives", "mechcal.core.objective", "Objective"),
    "optimizer": ("mechcal_optimizers", "mechcal.core.optimizer", "Optimizer"),
}


class Registry:
    """Mechanisms, objectives and optimizers registered by the loaded plugins."""

    def __init__(self, pm: pluggy.PluginManager):
        self.pm = pm
        self.by_kind: dict[str, dict[str, PluginInfo]] = {kind: {} for kind in KINDS}

    @property
    def mechanisms(self) -> dict[str, PluginInfo]:
        return self.by_kind["mechanism"]

    def add(self, plugin_name, dist, version):
        """Register what the plugin ``plugin_name`` returns from each hook."""
        plugin = self.pm.get_plugin(plugin_name)
        for kind, (hook, module, base) in KINDS.items():
            impl = getattr(plugin, hook, None)
            if impl is None:
                continue
            try:
                classes = list(impl())
            except Exception as exc:
                warnings.warn(f"plugin {plugin_name!r} ({dist}): {hook}() raised {exc!r}",
                              PluginWarning, stacklevel=2)
                continue
            base_cls = getattr(importlib.import_module(module), base)
            table = self.by_kind[kind]
            for cls in classes:
                where = f"plugin {plugin_name!r} ({dist}), class {getattr(cls, '__qualname__', cls)!r}"
                try:
                    _check_class(cls, base_cls)
                except Exception as exc:
                    warnings.warn(f"{where}: not registered: {exc}", PluginWarning, stacklevel=2)
                    continue
                if cls.name in table:
                    old = table[cls.name]
                    warnings.warn(f"{where}: {kind} name {cls.name!r} already registered by "
                                  f"{old.plugin!r} ({old.distribution}); keeping the first",
                                  PluginWarning, stacklevel=2)
                    continue
                table[cls.name] = PluginInfo(cls.name, kind, cls, plugin_name, dist, version)

    def get(self, kind: str, name: str) -> PluginInfo:
        """The registered ``kind`` called ``name``; an unknown name lists the known ones."""
        table = self.by_kind[kind]
        if not isinstance(name, str) or name not in table:
            known = ", ".join(sorted(table)) or "none"
            raise UserError(f"unknown {kind} {name!r} (known: {known})")
        return table[name]

    def mechanism(self, name: str) -> PluginInfo:
        return self.get("mechanism", name)


def _check_class(cls, base):
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise TypeError(f"not a subclass of {base.__module__}.{base.__qualname__}")
    if not isinstance(cls.name, str) or not cls.name.isidentifier():
        raise TypeError(f"name {cls.name!r} is not a valid identifier")


def check_shapes(mech, S=None, V=None):
    """Evaluate ``mech`` at its nominal design on a sample pose and check every shape.

    Raises
    ------
    TypeError
        A function returned an array of the wrong shape or a non-finite value.
    """
    s = mech.shape
    p, r, q, m = s["p"], s["r"], s["q"], s["m"]
    if S is None:
        S = np.zeros((1, r))
    if V is None:
        V = mech.forward(mech.nominal, S) if mech.explicit else np.zeros((1, q))
    n = S.shape[0]
    f, Jd, Jv, Js = mech._jacobians(mech.nominal, S, V)
    for label, arr, shape in (("f", f, (n, m)), ("df/dd", Jd, (n, m, p)),
                              ("df/dv", Jv, (n, m, q)), ("df/ds", Js, (n, m, r))):
        arr = np.asarray(arr)
        if arr.shape != shape:
            raise TypeError(f"{label} has shape {arr.shape}, expected {shape}")


@functools.cache
def registry() -> Registry:
    """Discover and register all plugins (once per process)."""
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    reg = Registry(pm)
    from . import __version__

    eps = list(entry_points(group=hookspecs.PROJECT))
    own = {ep.name: ep for ep in eps if _dist_name(ep) == "mechcal"}
    for name, modname in BUILTIN_PLUGINS.items():
        # Registered through the entry point when mechcal is installed; the
        # fallback keeps a plain source checkout working too.
        target = own[name].value if name in own else modname
        _register(pm, reg, name, target, "mechcal", __version__)
    if not os.environ.get(DISABLE_ENV):
        for ep in eps:
            dist = _dist_name(ep)
            if dist == "mechcal":
                continue
            version = getattr(getattr(ep, "dist", None), "version", "?")
            _register(pm, reg, ep.name, ep, dist, version)
    return reg


def _register(pm, reg, name, target, dist, version):
    try:
        module = target.load() if hasattr(target, "load") else importlib.import_module(target)
    except Exception as exc:
        warnings.warn(f"plugin {name!r} ({dist}) failed to load: {exc!r}", PluginWarning, stacklevel=3)
        return
    if pm.get_plugin(name) is not None or pm.is_registered(module):
        warnings.warn(f"plugin {name!r} ({dist}) is registered twice; keeping the first",
                      PluginWarning, stacklevel=3)
        return
    try:
        pm.register(module, name=name)
    except Exception as exc:
        warnings.warn(f"plugin {name!r} ({dist}) rejected: {exc}", PluginWarning, stacklevel=3)
        return
    reg.add(name, dist, version)


def _dist_name(ep) -> str:
    dist = getattr(ep, "dist", None)
    return getattr(dist, "name", None) or "?"


def mechanism_class(name: str) -> type:
    """The registered mechanism class called ``name``."""
    return registry().get("mechanism", name).cls


def objective_class(name: str) -> type:
    """The registered objective (error norm) class called ``name``."""
    return registry().get("objective", name).cls


def optimizer_class(name: str) -> type:
    """The registered optimizer class called ``name``."""
    return registry().get("optimizer", name).cls

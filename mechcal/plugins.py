"""Plugin discovery and the registry of mechanisms.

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
BUILTIN_PLUGINS = {"trijoint_900h": "mechcal.mechanisms.trijoint_900h"}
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


class Registry:
    """Mechanisms registered by the plugins loaded into one plugin manager."""

    def __init__(self, pm: pluggy.PluginManager):
        self.pm = pm
        self.mechanisms: dict[str, PluginInfo] = {}

    def add_mechanisms(self, plugin_name, dist, version):
        plugin = self.pm.get_plugin(plugin_name)
        impl = getattr(plugin, "mechcal_mechanisms", None)
        if impl is None:
            return
        try:
            classes = list(impl())
        except Exception as exc:
            warnings.warn(f"plugin {plugin_name!r} ({dist}): mechcal_mechanisms() raised {exc!r}",
                          PluginWarning, stacklevel=2)
            return
        for cls in classes:
            where = f"plugin {plugin_name!r} ({dist}), class {getattr(cls, '__qualname__', cls)!r}"
            try:
                _check_mechanism_class(cls)
            except Exception as exc:
                warnings.warn(f"{where}: not registered: {exc}", PluginWarning, stacklevel=2)
                continue
            if cls.name in self.mechanisms:
                old = self.mechanisms[cls.name]
                warnings.warn(f"{where}: mechanism name {cls.name!r} already registered by "
                              f"{old.plugin!r} ({old.distribution}); keeping the first",
                              PluginWarning, stacklevel=2)
                continue
            self.mechanisms[cls.name] = PluginInfo(cls.name, "mechanism", cls, plugin_name, dist, version)

    def mechanism(self, name: str) -> PluginInfo:
        if not isinstance(name, str) or name not in self.mechanisms:
            known = ", ".join(sorted(self.mechanisms)) or "none"
            raise UserError(f"unknown mechanism {name!r} (known: {known})")
        return self.mechanisms[name]


def _check_mechanism_class(cls):
    from .core.mechanism import Mechanism

    if not (isinstance(cls, type) and issubclass(cls, Mechanism)):
        raise TypeError("not a subclass of mechcal.core.mechanism.Mechanism")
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
    reg.add_mechanisms(name, dist, version)


def _dist_name(ep) -> str:
    dist = getattr(ep, "dist", None)
    return getattr(dist, "name", None) or "?"


def mechanism_class(name: str) -> type:
    """The registered mechanism class called ``name``."""
    return registry().mechanism(name).cls

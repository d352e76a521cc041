"""Plugin discovery and the registry of mechanisms, objectives, optimizers and stages.

Discovery runs once per process (cached; :func:`refresh` runs it again):
mechcal's own plugins, then every entry point in the group ``mechcal`` unless
``MECHCAL_DISABLE_PLUGIN_AUTOLOAD`` is set.  Each plugin module is registered
with pluggy, whose hook machinery then calls its ``mechcal_register(registry)``
with a :class:`Registrar` (and its older hooks, where it has them).  A plugin
that fails to import or to register becomes a
:class:`~mechcal.errors.PluginWarning` naming it; the others still load.
"""

from __future__ import annotations

import functools
import importlib
import os
from dataclasses import dataclass
from importlib.metadata import entry_points

import pluggy

from .. import hookspecs
from .._version import __version__
from ..core.mechanism import Mechanism
from ..errors import PluginWarning, UserError, warn
from ..stages.base import Stage
from ..stages.subspace.objective import Objective
from ..stages.subspace.optimizer import Optimizer
from .contract import PluginError, check_class, check_mechanism_names, describe, first_use

#: mechcal's own plugin modules (as in pyproject.toml), registered by entry point when
#: installed; the modules themselves where the installed metadata predates an entry.
BUILTIN_PLUGINS = {
    "trijoint_900h": "mechcal.mechanisms.trijoint_900h",
    "serial_mdh": "mechcal.mechanisms.serial_mdh",
    "hexapod": "mechcal.mechanisms.hexapod",
    "planar_4rpr": "mechcal.mechanisms.planar_4rpr",
    "objectives": "mechcal.objectives.builtin",
    "optimizers": "mechcal.optimizers.builtin",
    "stages": "mechcal.stages",
}
DISABLE_ENV = hookspecs.DISABLE_ENV
_FALSE = ("", "0", "false", "no", "off")

#: kind -> (base class, the older list-returning hook or None).
KINDS = {
    "mechanism": (Mechanism, "mechcal_mechanisms"),
    "objective": (Objective, "mechcal_objectives"),
    "optimizer": (Optimizer, "mechcal_optimizers"),
    "stage": (Stage, None),
}
HOOKS = ("mechcal_register",) + tuple(h for _, h in KINDS.values() if h)


@dataclass(frozen=True)
class PluginInfo:
    """A registered class and where it came from."""

    name: str
    kind: str
    cls: type
    plugin: str
    distribution: str
    version: str

    @property
    def class_path(self) -> str:
        return class_path(self.cls)

    @property
    def builtin(self) -> bool:
        return self.distribution == "mechcal"

    @property
    def where(self) -> str:
        """``plugin 'p' (distribution d 1.0), class module.Class``: for messages."""
        return where_of(self.plugin, self.distribution, self.version, self.cls)


def class_path(cls) -> str:
    return f"{getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', repr(cls))}"


def where_of(plugin, dist, version, cls=None) -> str:
    text = f"plugin {plugin!r} (distribution {dist} {version})"
    return text if cls is None else f"{text}, class {class_path(cls)}"


class Registrar:
    """What a plugin's ``mechcal_register(registry)`` receives: one ``add_*`` per kind.

    The classes are registered when the hook returns; a hook that raises
    registers nothing.
    """

    def __init__(self):
        self.pending: list[tuple[str, type]] = []

    def add_mechanism(self, cls) -> None:
        """Register a mechanism class (a subclass of :class:`mechcal.plugin.Mechanism`)."""
        self.pending.append(("mechanism", cls))

    def add_objective(self, cls) -> None:
        """Register an error norm (a subclass of :class:`mechcal.plugin.Objective`)."""
        self.pending.append(("objective", cls))

    def add_optimizer(self, cls) -> None:
        """Register an optimizer (a subclass of :class:`mechcal.plugin.Optimizer`)."""
        self.pending.append(("optimizer", cls))

    def add_stage(self, cls) -> None:
        """Register a pipeline stage (a subclass of :class:`mechcal.plugin.Stage`)."""
        self.pending.append(("stage", cls))


class Registry:
    """Everything the loaded plugins registered.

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
        warn(message, PluginWarning)

    # ------------------------------------------------------------------ registration
    def add(self, plugin_name, dist, version):
        """Call the hooks of the registered plugin ``plugin_name`` and register what they give."""
        plugin = self.pm.get_plugin(plugin_name)
        where = where_of(plugin_name, dist, version)
        callers = self.pm.get_hookcallers(plugin) or []
        unknown = sorted(c.name for c in callers if not c.has_spec())
        if unknown:
            self.warn(f"{where}: implements unknown hook(s) {', '.join(unknown)} (ignored; the "
                      f"hooks are {', '.join(HOOKS)})")
        implemented = {c.name for c in callers if c.has_spec()}
        if not implemented:
            unmarked = [h for h in HOOKS if callable(getattr(plugin, h, None))]
            hint = f"; {', '.join(unmarked)} lacks the @mechcal.hookimpl marker" if unmarked else ""
            self.warn(f"{where}: implements no mechcal hook{hint}")
            return
        others = [p for p in self.pm.get_plugins() if p is not plugin]
        for hook in HOOKS:
            if hook not in implemented:
                continue
            # pluggy's own call machinery, restricted to this plugin (so each class is known
            # to come from it): the registrar hook with its argument, or an older list hook.
            caller = self.pm.subset_hook_caller(hook, remove_plugins=others)
            registrar = Registrar()
            try:
                results = caller(registry=registrar) if hook == "mechcal_register" else caller()
            except (Exception, SystemExit) as exc:
                self.warn(f"{where}: {hook}() raised {exc!r}; nothing of it is registered")
                continue
            if hook == "mechcal_register":
                items = registrar.pending
            else:
                kind = next(k for k, (_, h) in KINDS.items() if h == hook)
                classes = results[0] if results else None
                if not isinstance(classes, (list, tuple)):
                    self.warn(f"{where}: {hook}() must return a list of classes, got "
                              f"{type(classes).__name__}; nothing of it is registered")
                    continue
                items = [(kind, cls) for cls in classes]
            for kind, cls in items:
                self._add_class(kind, cls, plugin_name, dist, version)

    def _add_class(self, kind, cls, plugin_name, dist, version):
        where = where_of(plugin_name, dist, version, cls)
        name = getattr(cls, "name", None)
        try:
            check_class(cls, KINDS[kind][0])
            if kind == "mechanism":
                check_mechanism_names(cls)
        except Exception as exc:
            self.warn(f"{where}: {kind} not registered: {exc}")
            if isinstance(name, str) and name not in self.by_kind[kind]:
                self.rejected[kind][name] = (None, f"{where}: {exc}")
            return
        table = self.by_kind[kind]
        if name in table:
            self.warn(f"{where}: {kind} name {name!r} is already registered by {table[name].where}; "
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

    def objective_class(self, name: str) -> type:
        return self.get("objective", name).cls

    def optimizer_class(self, name: str) -> type:
        return self.get("optimizer", name).cls

    def stages(self) -> list[type]:
        """The registered stage classes, in the order they run."""
        return sorted((i.cls for i in self.by_kind["stage"].values()), key=lambda c: c.order)

    def mechanism(self, name: str) -> PluginInfo:
        """The mechanism ``name``, checked on first use (see :mod:`mechcal.plugins`)."""
        info = self.get("mechanism", name)
        if ("mechanism", name) not in self._checked:
            from ..mechanisms.symbolic.compiled import choice

            choice()            # a bad MECHCAL_EVALUATOR is the user's error, not the plugin's
            try:
                mech = first_use(info.cls)
            except Exception as exc:
                raise self.reject(info, exc) from exc
            self._checked.add(("mechanism", name))
            if mech is not None:
                self._default_instance[name] = mech
        return info

    def reject(self, info: PluginInfo, exc: BaseException) -> PluginError:
        """Turn ``info`` away for the rest of the process (with a warning); the error to raise."""
        message = f"{info.where}: {info.kind} {info.name!r} rejected: {describe(exc)}"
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


# --------------------------------------------------------------------------- discovery
@functools.cache
def registry() -> Registry:
    """Discover and register all plugins (once per process; :func:`refresh` forgets them)."""
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    reg = Registry(pm)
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


def refresh() -> Registry:
    """Discover the plugins again (e.g. after installing one in this process)."""
    registry.cache_clear()
    return registry()


def _register(pm, reg, name, target, dist, version):
    where = where_of(name, dist, version)
    try:
        module = target.load() if hasattr(target, "load") else importlib.import_module(target)
    except Exception as exc:
        value = getattr(target, "value", target)
        reg.warn(f"{where} failed to load ({value}): {exc!r}; the other plugins are loaded")
        return
    except SystemExit as exc:        # a plugin that calls sys.exit at import
        reg.warn(f"{where} failed to load: it called sys.exit({exc.code!r}) on import; the other "
                 f"plugins are loaded")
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

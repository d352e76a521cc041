"""The plugin contract: the hooks a mechcal plugin may implement.

A plugin is a module with functions marked ``@mechcal.hookimpl`` (from
``mechcal.plugin``) and named like the specifications below.  Plugins are
found through the entry-point group ``mechcal`` (the entry point names the
module)::

    [project.entry-points.mechcal]
    my_machine = "my_package.mechcal_plugin"

The hook to implement is :func:`mechcal_register`: mechcal calls it, through
pluggy, with a registrar object on which the plugin registers what it adds::

    @mechcal.plugin.hookimpl
    def mechcal_register(registry):
        registry.add_mechanism(MyMachine)

mechcal's own mechanisms, objectives, optimizers and pipeline stages register
through the same entry points and the same hook.  The older hooks
``mechcal_mechanisms()``, ``mechcal_objectives()`` and ``mechcal_optimizers()``
(no arguments, a list of classes returned) are still honoured.  Set
``MECHCAL_DISABLE_PLUGIN_AUTOLOAD=1`` to load only mechcal's own plugins.

What mechcal guarantees a plugin, and checks of it (:mod:`mechcal.plugins`):

* A plugin that fails to import, implements no hook, misspells one, or whose
  hook raises or returns something other than a list is skipped with a
  :class:`~mechcal.errors.PluginWarning` naming the plugin and its
  distribution; the other plugins still load.
* A class is registered only if it subclasses the base class of its kind and
  has a ``name`` that is a valid identifier, unique within its kind (a second
  class of the same name is skipped with a warning; the first stays).
* A mechanism's names and kinds are checked at registration where the class
  declares them, and again on the instance when it is first used (one name
  validator, :mod:`mechcal.core.names`).  At first use it is also built from
  its default design and evaluated on a sample pose, and the shapes of
  ``evaluate``'s arrays are checked.  A mechanism that fails is rejected: a
  PluginWarning and a :class:`mechcal.plugins.PluginError` name the plugin,
  the distribution and the class.
* ``mechcal plugins --check NAME`` runs everything above and compares the
  Jacobians with central finite differences on a few sample poses.

Checking at first use rather than at import keeps ``import mechcal`` cheap:
building a symbolic mechanism may generate code (seconds, once per cache), and
no process should pay that for plugins it does not use.
"""

from __future__ import annotations

import pluggy

PROJECT = "mechcal"
#: The entry-point group plugins are found through.
ENTRY_POINT_GROUP = PROJECT
#: Set (to anything but ``0``/``false``/``no``/``off``) to load only mechcal's own plugins.
DISABLE_ENV = "MECHCAL_DISABLE_PLUGIN_AUTOLOAD"

hookspec = pluggy.HookspecMarker(PROJECT)
#: Marker for hook implementations in plugins: ``@mechcal.plugin.hookimpl``.
hookimpl = pluggy.HookimplMarker(PROJECT)

__all__ = ["PROJECT", "ENTRY_POINT_GROUP", "DISABLE_ENV", "hookspec", "hookimpl", "mechcal_register",
           "mechcal_mechanisms", "mechcal_objectives", "mechcal_optimizers"]


@hookspec
def mechcal_register(registry):
    """Register what this plugin adds.

    Parameters
    ----------
    registry : mechcal.plugins.Registrar
        Call its methods, once per class:

        ``registry.add_mechanism(cls)``
            A subclass of :class:`mechcal.plugin.Mechanism` (the contract is the
            docstring of :mod:`mechcal.core.mechanism`): a class attribute
            ``name`` (a valid identifier, unique among the mechanisms:
            ``mechcal.load_mechanism(name)``, ``mechanism: {name: ...}`` in a
            pipeline) and a one-line ``description``; the mappings
            ``parameters``, ``inputs``, ``outputs`` (and ``constraints``) of
            name to kind; ``evaluate(d, S, V)``; ``default_design()`` where
            the mechanism has one.  The class is imported, not instantiated,
            at registration: importing the plugin must stay cheap (import
            sympy inside the methods that need it).
        ``registry.add_objective(cls)``
            A subclass of :class:`mechcal.plugin.Objective`: an error norm
            mapping a population of error sets ``(P, n, q)`` to ``(P,)``
            (``subspace.objectives`` in a pipeline).
        ``registry.add_optimizer(cls)``
            A subclass of :class:`mechcal.plugin.Optimizer`: minimises a
            search problem a population at a time (``subspace.optimizer``);
            its constructor takes ``population``, ``evaluations``, ``seed``
            and the options of the pipeline's ``optimizer.options``.
        ``registry.add_stage(cls)``
            A subclass of :class:`mechcal.plugin.Stage`: a pipeline stage with
            its own settings block (the key is the class's ``name``).

    Returns
    -------
    None
    """


@hookspec
def mechcal_mechanisms():
    """Older form of ``registry.add_mechanism``: return a list of mechanism classes."""


@hookspec
def mechcal_objectives():
    """Older form of ``registry.add_objective``: return a list of objective classes."""


@hookspec
def mechcal_optimizers():
    """Older form of ``registry.add_optimizer``: return a list of optimizer classes."""

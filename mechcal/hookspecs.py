"""The plugin contract: the hooks a mechcal plugin may implement.

A plugin is a module (or object) with functions marked ``@mechcal.hookimpl``
named like the specifications below.  Third-party plugins are found through
the entry-point group ``mechcal``::

    [project.entry-points.mechcal]
    my_machine = "my_package.mechcal_plugin"

mechcal's own mechanisms register through the same entry points and hooks.
Set ``MECHCAL_DISABLE_PLUGIN_AUTOLOAD=1`` to load only mechcal's own plugins.
"""

from __future__ import annotations

import pluggy

PROJECT = "mechcal"

hookspec = pluggy.HookspecMarker(PROJECT)
#: Marker for hook implementations in plugins: ``@mechcal.hookimpl``.
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def mechcal_mechanisms():
    """Return the mechanism classes this plugin adds.

    Returns
    -------
    list of type
        Subclasses of :class:`mechcal.core.mechanism.Mechanism`, each with a
        unique class attribute ``name`` (a valid identifier) and a
        ``default_design()`` (or requiring the user to pass a design).  At
        registration mechcal builds each one from its default design and checks
        the shapes that ``f``, ``df/dd``, ``df/dv`` and ``df/ds`` return on a
        sample pose; a mechanism that fails is skipped with a warning that
        names the plugin and the class.
    """


@hookspec
def mechcal_objectives():
    """Return the objective (error norm) classes this plugin adds.

    Returns
    -------
    list of type
        Subclasses of :class:`mechcal.core.objective.Objective` with a unique
        ``name``.  An objective maps a population of error sets ``(P, n, q)``
        to ``(P,)`` values in one vectorised call.
    """


@hookspec
def mechcal_optimizers():
    """Return the optimizer classes this plugin adds.

    Returns
    -------
    list of type
        Subclasses of :class:`mechcal.core.optimizer.Optimizer` with a unique
        ``name``.  An optimizer minimises a
        :class:`~mechcal.core.optimizer.SearchProblem`, evaluating a whole
        population per call.
    """

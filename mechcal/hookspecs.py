"""The plugin contract: the hooks a mechcal plugin may implement.

A plugin is a module with functions marked ``@mechcal.hookimpl`` and named
like the specifications below.  Each hook takes no argument and returns a list
of classes; a plugin implements any subset of them.  Plugins are found through
the entry-point group ``mechcal`` (the entry point names the module)::

    [project.entry-points.mechcal]
    my_machine = "my_package.mechcal_plugin"

mechcal's own mechanisms, objectives and optimizers register through the
same entry points and hooks.  Set ``MECHCAL_DISABLE_PLUGIN_AUTOLOAD=1`` to load
only mechcal's own plugins.

What mechcal guarantees a plugin, and checks of it (:mod:`mechcal.plugins`):

* A plugin that fails to import, implements no hook, misspells one, or whose
  hook raises or returns something other than a list is skipped with a
  :class:`~mechcal.errors.PluginWarning` naming the plugin and its
  distribution; the other plugins still load.
* A class is registered only if it subclasses the base class of its kind and
  has a ``name`` that is a valid identifier, unique within its kind (a second
  class of the same name is skipped with a warning; the first stays).
* A mechanism's names and kinds are checked at registration where the class
  declares them, and again on the instance when it is first used: valid
  identifiers, unique, parameters/inputs/outputs distinct from each other,
  kinds ``'length'`` or ``'angle'``.  At first use it is also built from its
  default design and evaluated on a sample pose, and the shapes of ``f``,
  ``df/dd``, ``df/dv`` and ``df/ds`` are checked.  A mechanism that fails is
  rejected: a PluginWarning and a :class:`mechcal.plugins.PluginError` name
  the plugin, the distribution and the class.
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
#: Marker for hook implementations in plugins: ``@mechcal.hookimpl``.
hookimpl = pluggy.HookimplMarker(PROJECT)

__all__ = ["PROJECT", "ENTRY_POINT_GROUP", "DISABLE_ENV", "hookspec", "hookimpl",
           "mechcal_mechanisms", "mechcal_objectives", "mechcal_optimizers"]


@hookspec
def mechcal_mechanisms():
    """Return the mechanism classes this plugin adds.

    Returns
    -------
    list of type
        Subclasses of :class:`mechcal.core.mechanism.Mechanism` (usually of
        :class:`mechcal.mechanisms.symbolic.SymbolicMechanism`), each with

        * a class attribute ``name``: a valid identifier, unique among the
          mechanisms (``mechcal.load_mechanism(name)``, ``mechanism:`` in a
          pipeline), and a one-line ``description`` for ``mechcal plugins``;
        * ``parameter_names``/``_kinds``, ``input_names``/``_kinds``,
          ``output_names``/``_kinds``, ``constraint_names``/``_kinds`` (class
          attributes, or set in ``__init__`` before ``Mechanism.__init__``);
          kinds are ``'length'`` or ``'angle'`` in the mechanism's
          ``length_unit`` and ``angle_unit``;
        * ``default_design()`` returning the design used when the user names
          none (or no such method: the user must then give a design);
        * the constraint functions ``f(d, s, v) = 0`` and their Jacobians,
          vectorised over poses (the symbolic helper derives them), and where it
          can, inverse kinematics (``_inverse`` closed form, or an initial guess
          ``_initial_inputs`` for Newton's method) for simulation, and forward
          kinematics (``_forward``, or ``_initial_outputs`` for Newton's method).

        The classes are imported, not instantiated, at registration: importing
        the plugin must stay cheap (import sympy inside the methods that need it).
    """


@hookspec
def mechcal_objectives():
    """Return the objective (error norm) classes this plugin adds.

    Returns
    -------
    list of type
        Subclasses of :class:`mechcal.core.objective.Objective` with a unique
        ``name`` (``subspace.objectives`` in a pipeline) and a ``description``.
        An objective maps a population of error sets ``(P, n, q)`` to ``(P,)``
        values in one vectorised call; its constructor takes the options it
        declares in ``options`` (with defaults).
    """


@hookspec
def mechcal_optimizers():
    """Return the optimizer classes this plugin adds.

    Returns
    -------
    list of type
        Subclasses of :class:`mechcal.core.optimizer.Optimizer` with a unique
        ``name`` (``subspace.optimizer`` in a pipeline) and a ``description``.
        An optimizer minimises a :class:`~mechcal.core.optimizer.SearchProblem`,
        evaluating a whole population per call; its constructor takes
        ``population``, ``evaluations`` and ``seed``.
    """

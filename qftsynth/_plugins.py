"""What the core finds without naming it: the command modules and ``compare`` add-ons that an
application registers as entry points of the installed distribution.

The telescope application (:mod:`qftsynth.gbt`) declares its subcommands (``gbt``, ``esc``) in
the group :data:`COMMANDS` and its compare add-on (the surrogate's simulations) in
:data:`COMPARE_ADDONS` (``pyproject.toml``, ``[project.entry-points]``); another package can
plug its own in the same way.  The core's import graph then never reaches the application
(``tests/repo/test_import_graph.py`` asserts it).
"""

from __future__ import annotations

from importlib.metadata import entry_points

__all__ = ["COMMANDS", "COMPARE_ADDONS", "MIMO_COMPARE_ADDONS", "registered"]

#: modules exposing ``add_parser(subparsers)``: one subcommand each
COMMANDS = "qftsynth.commands"
#: classes of :class:`qftsynth.compare.CompareAddon`, built with no argument
COMPARE_ADDONS = "qftsynth.compare_addons"
#: classes built with no argument with ``applies(mimo_problem)`` and
#: ``run(mimo_problem, designs, names, *, seed)`` returning a
#: :class:`qftsynth.compare.CompareExtra`: add-ons of ``qftsynth compare`` on MIMO problems
#: (:mod:`qftsynth.mimo.compare`); none is registered by the core
MIMO_COMPARE_ADDONS = "qftsynth.mimo_compare_addons"


def registered(group: str) -> list:
    """The objects registered under ``group``, loaded, in the order of their names."""
    return [ep.load() for ep in sorted(entry_points(group=group), key=lambda e: e.name)]

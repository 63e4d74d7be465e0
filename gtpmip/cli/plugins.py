"""What the robots (and any other package) add to the ``gtpmip`` command line.

A plugin is a module with ``register(cli: Registry)``.  The built-in ones are named in
:data:`BUILTIN`; other installed packages add theirs under the ``gtpmip.cli`` entry-point group.
Registration must stay cheap (argparse only): a plugin imports its heavy packages (pymunk, PlaCo,
meshcat) when its command runs, so ``gtpmip check`` pays for none of them.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import entry_points

BUILTIN = ("gtpmip.robots.warehouse.cli", "gtpmip.robots.digit.view")

# after a solve: (parsed arguments, the plan as a dict, the problem's IR) -> exit status, or None to pass
AfterSolve = Callable[[argparse.Namespace, dict, object], "int | None"]


@dataclass
class Registry:
    """The hooks plugins fill: subcommands of their own, options of ``gtpmip solve``, and what runs
    after a solve that found a plan (``--execute``)."""

    subcommands: argparse._SubParsersAction
    solve_parser: argparse.ArgumentParser
    after_solve: list[AfterSolve] = field(default_factory=list)

    def add_subcommand(self, name: str, help: str) -> argparse.ArgumentParser:
        """A new ``gtpmip NAME`` subcommand; the plugin sets its ``run`` with ``set_defaults(run=...)``."""
        return self.subcommands.add_parser(name, help=help)


def load_plugins(registry: Registry) -> None:
    """Register the built-in plugins, then those of the ``gtpmip.cli`` entry points."""
    for name in BUILTIN:
        importlib.import_module(name).register(registry)
    for point in entry_points(group="gtpmip.cli"):
        point.load()(registry)

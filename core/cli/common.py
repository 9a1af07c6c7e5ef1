"""Options shared by the verbs that load plugins."""

from __future__ import annotations

import argparse


def plugin_options() -> argparse.ArgumentParser:
    """A parent parser with --plugins, --stage, --set and --config."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("plugins and configuration")
    g.add_argument("--plugins", metavar="LIST",
                   help="comma-separated plugin names to load (default: $CELL_PLUGINS, then the config file)")
    g.add_argument("--stage", action="append", default=[], metavar="STAGE=PLUGIN",
                   help="choose the plugin for a stage when several could provide it (repeatable)")
    g.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="sets",
                   help="override a config value (repeatable); VALUE is read as TOML, else as text")
    g.add_argument("--config", metavar="FILE", help="config file (default: ./cell.toml or [tool.cell] in ./pyproject.toml)")
    return p


def verb_subparsers(sub: argparse._SubParsersAction, name: str, help_text: str) -> argparse._SubParsersAction:
    """The sub-verb collection of the top-level verb ``name`` (``cell train …``, ``cell eval …``),
    creating the verb if no module has yet; several modules add sub-verbs to the same verb."""
    parser = sub.choices.get(name)
    if parser is None:
        from cell.core.cli.output import err

        parser = sub.add_parser(name, help=help_text)

        def usage(args: argparse.Namespace) -> int:
            err(f"use: cell {name} VERB …")
            return 2

        parser.set_defaults(func=usage)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action
    return parser.add_subparsers(dest=f"{name}_verb", metavar="VERB")


SHARED_VERBS: dict[str, str] = {"train": "train a learned stage", "eval": "evaluate a stage or whole episodes"}
"""Top-level verbs to which several modules and plugins add sub-verbs, with their help."""


class CommandGroups:
    """Handed to :func:`~cell.core.hookspecs.cell_add_commands` as ``groups``:
    ``groups("train")`` is the sub-verb collection of ``cell train`` (created if needed), so a
    plugin adds ``cell train NAME`` with ``groups("train").add_parser(NAME, …)``."""

    def __init__(self, subparsers: argparse._SubParsersAction) -> None:
        self.subparsers = subparsers

    def __call__(self, verb: str, help_text: str | None = None) -> argparse._SubParsersAction:
        return verb_subparsers(self.subparsers, verb, help_text or SHARED_VERBS.get(verb, f"{verb} commands"))

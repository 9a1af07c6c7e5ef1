"""Entry point of the ``cell`` command."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

import structlog

from cell import __version__
from cell.core.cli import plugins_cmd, run_cmd
from cell.core.cli.common import CommandGroups
from cell.core.cli.output import err
from cell.core.discovery import CellPlugins, parse_plugin_list, plugin_commands
from cell.core.errors import (
    CellError,
    ConfigError,
    PluginError,
    UsageError,
)
from cell.core.logs import configure_logging

log = structlog.get_logger(__name__)


def _prescan_plugins(argv: Sequence[str]) -> list[str]:
    for i, a in enumerate(argv):
        if a == "--plugins" and i + 1 < len(argv):
            return parse_plugin_list(argv[i + 1])
        if a.startswith("--plugins="):
            return parse_plugin_list(a.split("=", 1)[1])
    return parse_plugin_list(os.environ.get("CELL_PLUGINS"))


_VALUED = {"--plugins", "--log-level"}
"""Top-level options that take a value (skipped when looking for the verb)."""


def _words(argv: Sequence[str], n: int = 2) -> list[str]:
    """The first ``n`` positional words of ``argv`` (the verb and its sub-verb), as far as
    there are any."""
    words: list[str] = []
    skip = False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in _VALUED:
            skip = True
            continue
        if not a.startswith("-"):
            words.append(a)
            if len(words) == n:
                break
    return words


def _command_owners(argv: Sequence[str], commands: dict[str, str]) -> tuple[list[str], list[str]]:
    """Plugins to load for the command in ``argv``, from the installed plugins' declared
    commands (entry points ``cell.commands``: ``verb`` or ``verb.subverb`` → plugin): the
    owner of the command itself (required), and, where only a shared verb is given
    (``cell train --help``), every plugin with a sub-verb of it (loaded if they can be).
    ``commands``: :func:`plugin_commands`."""
    words = _words(argv)
    if not words:
        return [], []
    if len(words) > 1 and f"{words[0]}.{words[1]}" in commands:
        return [commands[f"{words[0]}.{words[1]}"]], []
    if words[0] in commands:
        return [commands[words[0]]], []
    group = sorted({p for k, p in commands.items() if k.startswith(words[0] + ".")})
    return [], group


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        err(message)
        raise SystemExit(2)


def build_parser(extra_plugins: CellPlugins | None = None,
                 commands: dict[str, str] | None = None) -> argparse.ArgumentParser:
    """The full parser, with the subcommands of ``extra_plugins`` added and the declared
    commands of the others listed (``commands``: :func:`plugin_commands`, read if not given)."""
    parser = _Parser(prog="cell", description="cell: language-instructed robotic assembly with swappable "
                                              "grounding, pose, grasp, motion and driver plugins.")
    parser.add_argument("--version", action="version", version=f"cell {__version__}")
    parser.add_argument("--plugins", dest="global_plugins", metavar="LIST",
                        help="plugins to load for this invocation (their commands are added); as for `cell run`")
    parser.add_argument("--log-json", action="store_true", help="log JSON lines to standard error")
    parser.add_argument("--log-level", default="warning", choices=["debug", "info", "warning", "error"],
                        help="log level (default: warning)")
    parser.add_argument("-v", "--verbose", action="store_const", const="info", dest="log_level_v",
                        help="log at info level")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    plugins_cmd.add_parser(sub)
    run_cmd.add_parser(sub)
    from cell.core.cli import builtin_commands
    builtin_commands.add_parsers(sub)
    if extra_plugins is not None:
        extra_plugins.safe_call("cell_add_commands", subparsers=sub, groups=CommandGroups(sub))
    for key, plugin in sorted((plugin_commands() if commands is None else commands).items()):  # not loaded: listed
        verb = key.split(".", 1)[0]
        if verb not in sub.choices:
            sub.add_parser(verb, help=f"commands of the {plugin} plugin (cell {verb} --help)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 1 failed check or episode, 2 usage)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    configure_logging(json_lines="--log-json" in argv)
    extra = None
    names = _prescan_plugins(argv)
    commands = plugin_commands()
    owners, group = _command_owners(argv, commands)
    names = [*names, *(o for o in owners if o not in names)]  # a plugin's command loads that plugin
    if names or group:
        extra = CellPlugins()
        try:
            extra.load(names)
        except CellError as exc:
            configure_logging()
            err(str(exc))
            return 2
        for name in group:  # the sub-verbs of a shared verb, for its help: a broken plugin is reported
            try:
                extra.load([name])
            except CellError as exc:
                log.warning("plugin commands not available", plugin=name, error=str(exc))
    parser = build_parser(extra, commands)
    args = parser.parse_args(argv)
    configure_logging(json_lines=args.log_json, level=args.log_level_v or args.log_level)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    with _SigtermAsInterrupt() as sigterm:
        try:
            return int(args.func(args))
        except (UsageError, ConfigError, PluginError) as exc:
            err(str(exc))
            return 2
        except CellError as exc:
            err(f"{type(exc).__name__}: {exc}")
            return 1
        except KeyboardInterrupt:
            err("terminated" if sigterm.fired else "interrupted")
            return 143 if sigterm.fired else 130


class _SigtermAsInterrupt:
    """While entered, SIGTERM (``kill``, a scheduler ending a job) raises KeyboardInterrupt in the
    main thread, so a command's interrupt path runs (finished rows kept, worker pools terminated,
    one line) instead of the process vanishing and leaving its workers running; ``fired`` tells
    the two signals apart. The previous handler comes back on exit."""

    def __init__(self) -> None:
        self.fired = False
        self._previous: object = None
        self._installed = False

    def _on_term(self, signum: int, frame: object) -> None:
        self.fired = True
        raise KeyboardInterrupt

    def __enter__(self) -> "_SigtermAsInterrupt":
        import signal
        import threading
        if threading.current_thread() is threading.main_thread():
            try:
                self._previous = signal.signal(signal.SIGTERM, self._on_term)
                self._installed = True
            except (ValueError, OSError):  # not settable here (embedded interpreter)
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            import signal
            signal.signal(signal.SIGTERM, self._previous)  # type: ignore[arg-type]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

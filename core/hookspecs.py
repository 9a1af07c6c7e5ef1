"""Hook specifications of the ``cell`` pluggy project.

Stage implementations are *registered* through :func:`cell_register_stages` and then called
directly through their typed contracts (:mod:`cell.core.stages`); the remaining hooks are
broadcast events and extension points. Every hook's docstring is its reference documentation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import pluggy

PROJECT = "cell"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)

if TYPE_CHECKING:
    import argparse
    from pathlib import Path

    from cell.core.cli.common import CommandGroups
    from cell.core.config import ConfigSections
    from cell.core.data import EpisodeResult, EpisodeStart
    from cell.core.oracle import SimOracle
    from cell.core.orchestrator import Pipeline
    from cell.core.registry import StageRegistry
    from cell.core.stages import Driver, StageContext


@hookspec
def cell_register_stages(registry: "StageRegistry") -> None:
    """Register this plugin's stage implementations.

    Call ``registry.add(stage, name, factory, config_cls)`` once per implementation, where
    ``stage`` is one of ``grounding``, ``pose``, ``grasp``, ``motion``, ``driver``; ``name`` is
    the user-facing plugin name (normally the entry-point name); ``factory`` is a callable
    taking one config instance and returning a :class:`cell.core.stages.Stage` subclass of the
    stage's contract; ``config_cls`` is the dataclass whose fields are the plugin's config keys
    (section ``[name]`` of ``cell.toml``). Do no heavy work here: no model loading, no
    connection — that happens in the stage's ``setup``.
    """


@hookspec
def cell_add_config_sections(sections: "ConfigSections") -> None:
    """Declare config sections that do not belong to a stage implementation.

    Call ``sections.add(name, config_cls)``; the section ``[name]`` of ``cell.toml`` and
    ``--set name.key=value`` overrides are then validated against the dataclass
    ``config_cls``, and the validated instance is passed to :func:`cell_configure`.
    """


@hookspec
def cell_add_commands(subparsers: "argparse._SubParsersAction", groups: "CommandGroups") -> None:
    """Add subcommands to the ``cell`` command line.

    ``subparsers`` is the argparse sub-parser collection of the top-level parser: add a verb
    with ``subparsers.add_parser(verb, help=...)``. ``groups(verb)`` is the sub-verb
    collection of a verb several plugins share (``train``, ``eval``): add ``cell train NAME``
    with ``groups("train").add_parser(NAME, help=...)``. Set ``func`` through
    ``parser.set_defaults(func=callable)``; the callable receives the parsed
    ``argparse.Namespace`` and returns the process exit status (int).

    Declare every command in the distribution's entry points, group ``cell.commands``
    (``verb = "plugin"`` or ``"train.NAME" = "plugin"``): ``cell --help`` then lists it and
    ``cell VERB …`` loads the plugin without ``--plugins``; otherwise only plugins loaded for
    the invocation (``--plugins`` / ``CELL_PLUGINS``) contribute commands.
    """


@hookspec(firstresult=True)
def cell_make_recorder(path: "Path", pipeline: "Pipeline") -> Any:
    """Return an episode video recorder writing ``path`` (MP4) for ``pipeline``, attached to
    it (``cell run --record``, ``cell eval episodes --record-dir``), or None.

    The recorder is an observer of the lifecycle hooks; a simulation plugin may add views only
    it can render (a third-person camera, frames during execution). The first non-None result
    is used; with none, the command refuses ``--record``.
    """


@hookspec
def cell_configure(config: dict[str, Any]) -> None:
    """Receive the resolved configuration before the first episode.

    ``config`` maps section names to validated config instances (dataclasses) and the key
    ``"stages"`` to the stage → plugin mapping. Called once per run, after all plugins are
    loaded and stages resolved.
    """


@hookspec(firstresult=True)
def cell_make_oracle(driver: "Driver") -> "SimOracle | None":
    """Return the simulator oracle for ``driver`` if this plugin owns that simulated driver.

    Only simulation plugins implement this; return None for drivers that are not yours. The
    first non-None result is used. A real robot has no oracle, and the oracle plugins refuse
    to run without one.
    """


@hookspec
def cell_before_episode(episode: "EpisodeStart") -> None:
    """Called before an episode starts.

    ``episode`` (:class:`cell.core.data.EpisodeStart`) holds ``seed`` (int or None),
    ``instruction`` (str), ``plugins`` (stage → plugin name) and ``out_dir`` (str or None).
    Implementations observe; they must not raise (an exception is logged and ignored) and have
    no return value.
    """


@hookspec
def cell_after_episode(episode: "EpisodeStart", result: "EpisodeResult") -> None:
    """Called after an episode ends, successful or not, with the same ``episode`` as
    :func:`cell_before_episode` and ``result``, the :class:`cell.core.data.EpisodeResult`. Recorders write
    their files here. Must not raise; no return value."""


@hookspec
def cell_before_stage(step: str, plugin: str | None, inputs: dict[str, Any], context: "StageContext | None") -> None:
    """Called before each orchestrator step (``capture``, ``grounding``, ``pose``, ``grasp``,
    ``motion``, ``execute``, ``verify``).

    ``plugin``: the plugin that runs the step (None for the orchestrator's own steps);
    ``inputs``: the step's inputs by name (read-only — do not mutate); ``context``: the stage
    context. Safety monitors may inspect a plan here. Must not raise; no return value.
    """


@hookspec
def cell_after_stage(step: str, plugin: str | None, inputs: dict[str, Any], outputs: Any,
                     duration_s: float, context: "StageContext | None") -> None:
    """Called after a step succeeded, with the ``step`` name, the ``plugin`` that ran it, its
    ``inputs``, its ``outputs`` (the returned value), its wall-clock ``duration_s`` in seconds
    and the stage ``context``. Loggers, recorders and visualisers implement
    this. Must not raise; no return value."""


@hookspec
def cell_on_stage_error(step: str, plugin: str | None, error: BaseException, duration_s: float,
                        context: "StageContext | None") -> None:
    """Called when ``step`` (run by ``plugin``, with stage ``context``) raised after
    ``duration_s`` seconds. ``error`` is the exception (a
    :class:`cell.core.errors.CellError` for expected failures, a
    :class:`cell.core.errors.ContractViolation` wrapping anything else). The episode then ends
    as failed at this step. Must not raise; no return value."""

"""Stage resolution: which loaded implementation runs each stage.

Order, per stage: an explicit ``--stage stage=NAME``; else the single named plugin
(``--plugins`` / ``CELL_PLUGINS``) that provides it; else ``[stages]`` in the config file;
else the single installed plugin that declares the stage in its metadata. No candidate, or
several, is an error that lists the candidates of every unresolved stage.
"""

from __future__ import annotations

from typing import Iterable

from cell.core.data import STAGES
from cell.core.discovery import CellPlugins, installed_plugins
from cell.core.errors import PluginError, StageResolutionError, UsageError
from cell.core.registry import StageEntry


def parse_stage_overrides(items: Iterable[str]) -> dict[str, str]:
    """Parse ``--stage grounding=NAME`` values; :class:`UsageError` when malformed."""
    out: dict[str, str] = {}
    for item in items:
        stage, sep, name = item.partition("=")
        stage, name = stage.strip(), name.strip()
        if not sep or not name:
            raise UsageError(f"malformed --stage {item!r}: expected STAGE=PLUGIN")
        if stage not in STAGES:
            raise UsageError(f"--stage {item!r}: unknown stage {stage!r}; stages are {', '.join(STAGES)}")
        out[stage] = name
    return out


def _matching(plugins: CellPlugins, stage: str, name: str) -> list[StageEntry]:
    return [e for e in plugins.registry if e.stage == stage and (e.name == name or e.plugin == name)]


def resolve_stages(plugins: CellPlugins, *, named: list[str], config_stages: dict[str, str] | None = None,
                   overrides: dict[str, str] | None = None,
                   needed: Iterable[str] = STAGES) -> dict[str, StageEntry]:
    """Resolve each stage in ``needed`` to a registered entry, loading plugins as needed.

    ``named`` plugins must already be loaded. Raises :class:`StageResolutionError` listing
    candidates per unresolved stage, or :class:`PluginError` when an override or config entry
    names a plugin that does not provide the stage.
    """
    config_stages = config_stages or {}
    overrides = overrides or {}
    chosen: dict[str, StageEntry] = {}
    problems: dict[str, list[str]] = {}
    messages: list[str] = []
    installed = None
    for stage in needed:
        pick = overrides.get(stage)
        source = "--stage"
        if pick is None:
            among = sorted({e.plugin for e in plugins.registry if e.stage == stage and e.plugin in named})
            if len(among) > 1:
                problems[stage] = among
                messages.append(f"{stage}: several named plugins provide it ({', '.join(among)}); "
                                f"choose one with --stage {stage}=NAME")
                continue
            if len(among) == 1:
                pick, source = among[0], "--plugins"
        if pick is None and stage in config_stages:
            pick, source = config_stages[stage], "config [stages]"
        if pick is None:
            if installed is None:
                installed = installed_plugins()
            providers = sorted(n for n, info in installed.items() if stage in info.stages)
            if len(providers) == 1:
                pick, source = providers[0], "single installed provider"
            else:
                problems[stage] = providers
                messages.append(f"{stage}: " + (f"several installed plugins provide it ({', '.join(providers)}); "
                                                f"name one in --plugins or --stage {stage}=NAME"
                                                if providers else "no installed plugin provides it"))
                continue
        if not _matching(plugins, stage, pick):
            plugins.load([pick])
        entries = _matching(plugins, stage, pick)
        if len(entries) != 1:
            have = ", ".join(plugins.stages_of(pick)) or "no stages"
            raise PluginError(f"plugin {pick!r} (from {source}) does not provide stage {stage!r}; it provides {have}",
                              plugin=pick, stage=stage)
        chosen[stage] = entries[0]
    if problems:
        raise StageResolutionError("cannot resolve stages:\n  " + "\n  ".join(messages), problems)
    return chosen

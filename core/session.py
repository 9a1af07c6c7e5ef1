"""From command-line choices to a ready :class:`Pipeline`: read the config, load the named
plugins, resolve the stages, validate every config section, instantiate the stages."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from cell.core.config import ConfigSections, RawConfig, apply_overrides, build_config, find_config, load_config
from cell.core.data import STAGES
from cell.core.discovery import CellPlugins, installed_plugins, parse_plugin_list
from cell.core.errors import ConfigError
from cell.core.orchestrator import Pipeline
from cell.core.registry import StageEntry
from cell.core.resolve import parse_stage_overrides, resolve_stages


@dataclass
class Session:
    """Loaded plugins, resolved stages and validated configs of one invocation."""

    plugins: CellPlugins
    raw: RawConfig
    named: list[str]
    entries: dict[str, StageEntry] = field(default_factory=dict)
    configs: dict[str, Any] = field(default_factory=dict)
    stage_configs: dict[str, Any] = field(default_factory=dict)

    def resolved(self) -> dict[str, Any]:
        """The resolved configuration, as written beside results."""
        return {
            "config_file": str(self.raw.source) if self.raw.source else None,
            "plugins": list(self.plugins.loaded),
            "stages": {s: e.plugin for s, e in self.entries.items()},
            "sections": dict(self.configs),
            "stage_configs": {s: {"plugin": self.entries[s].plugin, "config": c} for s, c in self.stage_configs.items()},
        }

    def pipeline(self) -> Pipeline:
        """Instantiate every resolved stage with its validated config."""
        stages = {s: e.create(self.stage_configs.get(s)) for s, e in self.entries.items()}
        names = {s: e.plugin for s, e in self.entries.items()}
        self.plugins.safe_call("cell_configure", config={**self.configs, "stages": names})
        return Pipeline(stages=stages, plugin_names=names, hooks=self.plugins)


def plugin_names_from(cli_value: str | None, raw: RawConfig) -> list[str]:
    """``--plugins`` if given, else ``CELL_PLUGINS``, else the config file's ``plugins``."""
    if cli_value:
        return parse_plugin_list(cli_value)
    env = os.environ.get("CELL_PLUGINS")
    if env:
        return parse_plugin_list(env)
    return list(raw.plugins)


def _validate_sections(session: Session, set_sections: set[str]) -> None:
    sections = ConfigSections()
    session.plugins.safe_call("cell_add_config_sections", sections=sections)
    installed = installed_plugins()
    by_plugin: dict[str, list[StageEntry]] = {}
    for e in session.entries.values():
        by_plugin.setdefault(e.plugin, []).append(e)
    for name, values in session.raw.sections.items():
        if name in sections.sections:
            session.configs[name] = build_config(sections.sections[name], values, name)
            continue
        if name in by_plugin:
            valid: set[str] = set()
            for e in by_plugin[name]:
                valid |= {f.name for f in dataclasses.fields(e.config_cls)}
            unknown = sorted(set(values) - valid)
            if unknown:
                raise ConfigError(f"[{name}]: unknown key(s) {', '.join(unknown)}; valid keys: "
                                  f"{', '.join(sorted(valid)) or '(none)'}")
            continue
        if name in set_sections:
            raise ConfigError(f"--set {name}.…: {name!r} is not a loaded plugin or config section "
                              f"(loaded: {', '.join(session.plugins.loaded) or 'none'})")
        if name not in installed:
            raise ConfigError(f"config section [{name}] matches no installed plugin or declared section")
    for e in session.entries.values():
        values = session.raw.sections.get(e.plugin, {})
        own = {f.name for f in dataclasses.fields(e.config_cls)}
        cfg = build_config(e.config_cls, {k: v for k, v in values.items() if k in own}, e.plugin)
        session.stage_configs[e.stage] = cfg


def open_session(*, plugins: str | None = None, stages: Iterable[str] = (), sets: Iterable[str] = (),
                 config_path: str | Path | None = None, needed: Iterable[str] = STAGES) -> Session:
    """Read config, load plugins, resolve ``needed`` stages and validate configs.

    Raises :class:`ConfigError`, :class:`UsageError` or :class:`PluginError` subclasses.
    """
    sets = list(sets)
    path = Path(config_path) if config_path else find_config()
    raw = apply_overrides(load_config(path), sets)
    named = plugin_names_from(plugins, raw)
    cp = CellPlugins()
    cp.load(named)
    session = Session(plugins=cp, raw=raw, named=named)
    session.entries = resolve_stages(cp, named=named, config_stages=raw.stages,
                                     overrides=parse_stage_overrides(stages), needed=list(needed))
    set_sections = {s.split("=", 1)[0].split(".", 1)[0].strip() for s in sets}
    _validate_sections(session, set_sections)
    return session

"""Plugin discovery through entry points, isolated imports, and the cell plugin manager.

A plugin is an entry point in the group ``cell.plugins``; its name is what users type after
``--plugins``. Only the named entry points are imported. A plugin may also declare, without
being imported, which stages it provides: entry points in the group ``cell.stages`` named
``<plugin>.<stage>`` whose value is the factory (``module:attribute``). Listing and "single
installed provider" resolution read those declarations from metadata only.
"""

from __future__ import annotations

import functools
import importlib.metadata as md
from dataclasses import dataclass, field
from typing import Any, Iterable

import pluggy
import structlog

from cell.core import hookspecs
from cell.core.data import STAGES
from cell.core.errors import PluginError, PluginImportError, UnknownPluginError
from cell.core.extras import missing_dependency_hint
from cell.core.registry import StageRegistry

log = structlog.get_logger("cell.discovery")

PLUGIN_GROUP = "cell.plugins"
STAGE_GROUP = "cell.stages"


@dataclass(frozen=True)
class PluginInfo:
    """What metadata says about an installed plugin, read without importing it."""

    name: str
    value: str
    distribution: str | None
    version: str | None
    stages: tuple[str, ...] = ()
    factories: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The object ``cell plugins list --json`` prints."""
        return {"name": self.name, "stages": list(self.stages), "distribution": self.distribution,
                "version": self.version, "entry_point": self.value}


def _dist_of(ep: md.EntryPoint) -> tuple[str | None, str | None]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return None, None
    return dist.metadata["Name"], dist.version


def installed_plugins() -> dict[str, PluginInfo]:
    """Every plugin in the ``cell.plugins`` group, by name, with its declared stages.

    Reads distribution metadata only; no plugin module is imported.
    """
    declared: dict[str, dict[str, str]] = {}
    for ep in md.entry_points(group=STAGE_GROUP):
        plugin, _, stage = ep.name.rpartition(".")
        if plugin and stage in STAGES:
            declared.setdefault(plugin, {})[stage] = ep.value
    out: dict[str, PluginInfo] = {}
    for ep in md.entry_points(group=PLUGIN_GROUP):
        if ep.name in out:
            log.warning("duplicate plugin name", plugin=ep.name, value=ep.value)
            continue
        dist, version = _dist_of(ep)
        facts = declared.get(ep.name, {})
        out[ep.name] = PluginInfo(ep.name, ep.value, dist, version,
                                  tuple(s for s in STAGES if s in facts), dict(facts))
    return out


COMMAND_GROUP = "cell.commands"
"""Entry-point group of the top-level verbs plugins add: name = the verb, value = the plugin."""


def plugin_commands() -> dict[str, str]:
    """Verb → plugin name, for the verbs installed plugins declare (distribution metadata only;
    no plugin is imported)."""
    return {ep.name: ep.value for ep in md.entry_points(group=COMMAND_GROUP)}


def _entry_point(name: str) -> md.EntryPoint:
    for ep in md.entry_points(group=PLUGIN_GROUP):
        if ep.name == name:
            return ep
    raise UnknownPluginError(name, list(installed_plugins()))


class CellPlugins:
    """The plugin manager of one cell invocation: a pluggy manager for the ``cell`` hooks
    plus the :class:`StageRegistry` the loaded plugins filled."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self.registry = StageRegistry()
        self.loaded: dict[str, Any] = {}
        self.infos: dict[str, PluginInfo] = {}
        self._installed: dict[str, PluginInfo] | None = None

    def _installed_plugins(self) -> dict[str, PluginInfo]:
        if self._installed is None:  # one metadata scan per manager, not one per plugin
            self._installed = installed_plugins()
        return self._installed

    @property
    def hook(self) -> Any:
        """The pluggy hook relay (``plugins.hook.cell_after_stage(...)``)."""
        return self.pm.hook

    def load(self, names: Iterable[str]) -> None:
        """Import and register the named plugins, each in isolation.

        Raises :class:`UnknownPluginError` (name not installed) or :class:`PluginImportError`
        (``plugin 'x' failed to import: <reason> (distribution d)``) for the first failing
        name; plugins loaded before it stay loaded.
        """
        for name in names:
            if name in self.loaded:
                continue
            ep = _entry_point(name)
            dist, version = _dist_of(ep)
            try:
                obj = ep.load()
            except Exception as exc:  # noqa: BLE001 - any import-time failure is reported, not raised raw
                raise PluginImportError(
                    f"plugin {name!r} failed to import: {type(exc).__name__}: {exc} (distribution {dist or 'unknown'})"
                    f"{missing_dependency_hint(exc) if dist == 'cell-assembly' else ''}",
                    plugin=name) from exc
            self.register(name, obj, distribution=dist, version=version, value=ep.value)

    def register(self, name: str, obj: Any, *, distribution: str | None = None,
                 version: str | None = None, value: str = "") -> None:
        """Register an already imported plugin object (module or instance) under ``name``,
        validate its hook implementations and let it register its stages."""
        try:
            self.pm.register(obj, name=name)
            self.pm.check_pending()
        except pluggy.PluginValidationError as exc:
            if self.pm.is_registered(obj):
                self.pm.unregister(obj)
            raise PluginError(f"plugin {name!r} has invalid hook implementations: {exc}", plugin=name) from exc
        self.loaded[name] = obj
        self._guard_observers(name)
        info = self._installed_plugins().get(name)
        self.infos[name] = info or PluginInfo(name, value, distribution, version)
        for impl in self.pm.hook.cell_register_stages.get_hookimpls():
            if impl.plugin_name != name:
                continue
            self.registry.current_plugin = name
            try:
                impl.function(registry=self.registry)
            except PluginError:
                raise
            except Exception as exc:  # noqa: BLE001
                raise PluginError(f"plugin {name!r}: cell_register_stages raised {type(exc).__name__}: {exc}",
                                  plugin=name) from exc
            finally:
                self.registry.current_plugin = ""
        log.debug("plugin loaded", plugin=name, distribution=distribution,
                  stages=[e.stage for e in self.registry.by_plugin(name)])

    def stages_of(self, name: str) -> list[str]:
        """Stages a loaded plugin registered, in pipeline order."""
        have = {e.stage for e in self.registry.by_plugin(name)}
        return [s for s in STAGES if s in have]

    def _guard_observers(self, name: str) -> None:
        """Wrap the plain (non-wrapper) implementations of plugin ``name`` for the broadcast
        hooks, so that one that raises is logged and the call goes on to the others; wrappers
        (``@hookimpl(wrapper=True)``) are left as they are and run around the call."""
        for hook_name in BROADCAST_HOOKS:
            for impl in getattr(self.pm.hook, hook_name).get_hookimpls():
                if impl.plugin_name != name or impl.hookwrapper or getattr(impl, "wrapper", False):
                    continue
                impl.function = _logged_on_error(impl.function, hook_name, name)

    def safe_call(self, hook_name: str, **kwargs: Any) -> None:
        """Broadcast an event hook through pluggy (wrappers run); an implementation that raises
        is logged, never propagated."""
        try:
            getattr(self.pm.hook, hook_name)(**kwargs)
        except Exception as exc:  # noqa: BLE001 - a raising wrapper: observers must not break an episode
            log.warning("hook wrapper raised", hook=hook_name, error=f"{type(exc).__name__}: {exc}")


BROADCAST_HOOKS: tuple[str, ...] = (
    "cell_add_config_sections", "cell_add_commands", "cell_configure", "cell_before_episode",
    "cell_after_episode", "cell_before_stage", "cell_after_stage", "cell_on_stage_error")
"""Hooks called as events (:meth:`CellPlugins.safe_call`): every implementation runs, and one
that raises does not stop the others."""


def _logged_on_error(fn: Any, hook_name: str, plugin: str) -> Any:
    @functools.wraps(fn)
    def call(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - observers must not break an episode
            log.warning("hook implementation raised", hook=hook_name, plugin=plugin,
                        error=f"{type(exc).__name__}: {exc}")
            return None
    return call


def parse_plugin_list(text: str | None) -> list[str]:
    """Split ``a,b , c`` into names, dropping empties and duplicates (order kept)."""
    if not text:
        return []
    seen: list[str] = []
    for part in text.split(","):
        p = part.strip()
        if p and p not in seen:
            seen.append(p)
    return seen

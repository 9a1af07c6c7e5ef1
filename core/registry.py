"""The stage registry plugins fill through ``cell_register_stages``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

from cell.core.data import STAGES
from cell.core.errors import PluginError
from cell.core.stages import STAGE_CLASSES, EmptyConfig, Stage


@dataclass(frozen=True)
class StageEntry:
    """One registered implementation: (``stage``, ``name``) → ``factory(config)`` with its
    ``config_cls``; ``plugin`` is the plugin (entry point) that registered it."""

    stage: str
    name: str
    factory: Callable[[Any], Stage]
    config_cls: type
    plugin: str

    def create(self, config: Any | None = None) -> Stage:
        """Instantiate with ``config`` (default config when None) and check the contract."""
        cfg = self.config_cls() if config is None else config
        try:
            obj = self.factory(cfg)
        except Exception as exc:  # noqa: BLE001 - a plugin's factory may raise anything
            raise PluginError(f"plugin {self.name!r} ({self.stage}): factory raised "
                              f"{type(exc).__name__}: {exc}", plugin=self.name, stage=self.stage) from exc
        contract = STAGE_CLASSES[self.stage]
        if not isinstance(obj, contract):
            raise PluginError(f"plugin {self.name!r} ({self.stage}): factory returned "
                              f"{type(obj).__name__}, not a {contract.__name__}",
                              plugin=self.name, stage=self.stage)
        return obj


class StageRegistry:
    """Registered stage implementations keyed by (stage, name)."""

    def __init__(self) -> None:
        self._entries: dict[tuple[str, str], StageEntry] = {}
        self.current_plugin: str = ""

    def add(self, stage: str, name: str, factory: Callable[[Any], Stage], config_cls: type = EmptyConfig) -> None:
        """Register ``factory`` as the ``stage`` implementation called ``name``.

        Raises :class:`PluginError` for an unknown stage, a duplicate (stage, name), or a
        config class that is not a dataclass.
        """
        if stage not in STAGES:
            raise PluginError(f"plugin {name!r} registers unknown stage {stage!r}; stages are {', '.join(STAGES)}",
                              plugin=name, stage=stage)
        if (stage, name) in self._entries:
            raise PluginError(f"stage {stage!r} implementation {name!r} registered twice", plugin=name, stage=stage)
        if not (isinstance(config_cls, type) and dataclasses.is_dataclass(config_cls)):
            raise PluginError(f"plugin {name!r} ({stage}): config_cls must be a dataclass", plugin=name, stage=stage)
        if not callable(factory):
            raise PluginError(f"plugin {name!r} ({stage}): factory is not callable", plugin=name, stage=stage)
        self._entries[(stage, name)] = StageEntry(stage, name, factory, config_cls, self.current_plugin or name)

    def get(self, stage: str, name: str) -> StageEntry:
        """The entry for (stage, name); :class:`PluginError` if absent."""
        try:
            return self._entries[(stage, name)]
        except KeyError:
            have = ", ".join(self.names(stage)) or "none"
            raise PluginError(f"no {stage} implementation named {name!r} (registered: {have})",
                              plugin=name, stage=stage) from None

    def names(self, stage: str) -> list[str]:
        """Names registered for ``stage``, sorted."""
        return sorted(n for s, n in self._entries if s == stage)

    def by_plugin(self, plugin: str) -> list[StageEntry]:
        """Entries registered while loading ``plugin``."""
        return [e for e in self._entries.values() if e.plugin == plugin]

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self._entries.values())

    def __len__(self) -> int:
        return len(self._entries)

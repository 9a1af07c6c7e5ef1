"""Open only the driver stage of a session (for ``calibrate``, ``doctor``, ``record-frames``)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cell.core.errors import PluginError
from cell.core.session import Session, open_session
from cell.core.stages import Driver, StageContext


@dataclass
class OpenDriver:
    """The session, the driver instance (not yet set up), its plugin name and the config file."""

    session: Session
    driver: Driver
    plugin: str

    @property
    def config_file(self) -> Path | None:
        """The config file this invocation read (None when there was none)."""
        return self.session.raw.source

    def setup(self) -> None:
        """Connect the driver."""
        self.driver.setup(StageContext(plugin=self.plugin))

    def oracle(self) -> Any:
        """The simulator oracle of a simulated driver (None for real drivers)."""
        if not self.driver.simulated:
            return None
        return self.session.plugins.hook.cell_make_oracle(driver=self.driver)


def open_driver(args: argparse.Namespace) -> OpenDriver:
    """Resolve and instantiate the driver from ``--plugins`` / ``--stage`` / ``--set`` /
    ``--config`` (raises the session's ConfigError / PluginError)."""
    session = open_session(plugins=args.plugins or getattr(args, "global_plugins", None), stages=args.stage,
                           sets=args.sets, config_path=args.config, needed=["driver"])
    entry = session.entries["driver"]
    driver = entry.create(session.stage_configs.get("driver"))
    if not isinstance(driver, Driver):
        raise PluginError(f"plugin {entry.plugin!r}: its driver stage is not a Driver", plugin=entry.plugin, stage="driver")
    return OpenDriver(session, driver, entry.plugin)

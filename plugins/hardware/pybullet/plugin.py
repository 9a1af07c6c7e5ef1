"""Entry point of the ``pybullet`` plugin: registers the driver and provides its oracle."""

from __future__ import annotations

from cell.core.hookspecs import hookimpl
from cell.plugins.hardware.pybullet.driver import PyBulletConfig, PyBulletDriver


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    """Register the simulated cell as the ``driver`` stage ``pybullet``."""
    registry.add("driver", "pybullet", PyBulletDriver, PyBulletConfig)


@hookimpl
def cell_make_oracle(driver):  # type: ignore[no-untyped-def]
    """The ground-truth oracle of a :class:`PyBulletDriver`; None for other drivers."""
    if isinstance(driver, PyBulletDriver):
        from cell.plugins.hardware.pybullet.oracle import PyBulletOracle
        return PyBulletOracle(driver)
    return None

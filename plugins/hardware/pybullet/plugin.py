"""Entry point of the ``pybullet`` plugin: registers the driver, provides its oracle and its
episode recorder, and adds ``cell scene`` and ``cell datagen``."""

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


@hookimpl
def cell_make_recorder(path, pipeline):  # type: ignore[no-untyped-def]
    """The episode video recorder: eye-in-hand and third-person views (the latter, and frames
    during execution, for a :class:`PyBulletDriver`; other drivers get the captured images)."""
    from cell.plugins.hardware.pybullet.record import EpisodeRecorder
    return EpisodeRecorder(path).attach(pipeline)


@hookimpl
def cell_add_commands(subparsers):  # type: ignore[no-untyped-def]
    """``cell scene`` and ``cell datagen`` (with ``check`` and ``show``)."""
    from cell.plugins.hardware.pybullet import datagen_cmd, scene_cmd
    scene_cmd.add_parser(subparsers)
    datagen_cmd.add_parser(subparsers)

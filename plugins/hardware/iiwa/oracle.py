"""The simulator oracles of an emulated cell.

* :class:`EmulatedCellOracle`: :class:`PyBulletOracle` run on the emulator's thread (every call
  goes through :meth:`Plant.call`, between two FRI cycles). It exists when the iiwa driver's
  controller is a Sunrise emulator with the PyBullet plant in the same process, and it is what
  a separate emulator process serves through its sim service.
* :class:`RemoteCellOracle`: the same ground truth from a separate ``cell emulate sunrise
  --plant pybullet`` process, over its sim service (:mod:`cell.plugins.hardware.iiwa.simservice`).

A real robot has no oracle. A scene reset teleports the simulated arm: the emulated app then
restarts the overlay, and the client rebases on the new ipo position.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np

from cell.core.data import GroundingResult, PoseResult, Verification
from cell.core.language import SceneBlock
from cell.core.oracle import SimOracle, Task
from cell.plugins.hardware.iiwa.emulator.plant import PyBulletPlant

if TYPE_CHECKING:
    from cell.plugins.hardware.iiwa.simservice import SimClient


class EmulatedCellOracle(SimOracle):
    """Ground truth of the emulator's PyBullet cell. ``after_reset(plant)`` runs on the
    emulator thread right after a scene reset (e.g. to resynchronise a served gripper)."""

    def __init__(self, plant: PyBulletPlant, *, after_reset: Callable[[PyBulletPlant], None] | None = None) -> None:
        from cell.plugins.hardware.pybullet.oracle import PyBulletOracle
        self.plant = plant
        self.after_reset = after_reset
        self._inner = PyBulletOracle(plant)  # a PyBulletCell: .world, .config, .holding

    def reset(self, seed: int) -> Task:
        def job(p: PyBulletPlant) -> Task:
            task = self._inner.reset(seed)
            p.teleported = True
            if self.after_reset is not None:
                self.after_reset(p)
            return task
        return self.plant.call(job, timeout=120.0)

    @property
    def task(self) -> Task:
        return self.plant.call(lambda p: self._inner.task)

    def true_grounding(self, observation_size: tuple[int, int]) -> GroundingResult:
        return self.plant.call(lambda p: self._inner.true_grounding(observation_size))

    def true_poses(self) -> PoseResult:
        return self.plant.call(lambda p: self._inner.true_poses())

    def verify(self) -> Verification:
        return self.plant.call(lambda p: self._inner.verify(), timeout=120.0)

    def identify(self, grounding: GroundingResult) -> dict[str, int | None]:
        return self.plant.call(lambda p: self._inner.identify(grounding))

    def visible_boxes(self) -> dict[int, np.ndarray]:
        return self.plant.call(lambda p: self._inner.visible_boxes())

    def scene_blocks(self, T_world_cam: np.ndarray) -> tuple[SceneBlock, ...]:
        return self.plant.call(lambda p: self._inner.scene_blocks(T_world_cam))


class RemoteCellOracle(SimOracle):
    """Ground truth of a separate emulator process's PyBullet cell, through ``client`` (a
    connected :class:`SimClient`). Errors of the simulation come back typed (e.g.
    :class:`NothingGrounded`); transport errors are :class:`SimServiceError` /
    :class:`NotConnected`."""

    def __init__(self, client: "SimClient") -> None:
        self.client = client

    def reset(self, seed: int) -> Task:
        return self.client.reset(seed)

    @property
    def task(self) -> Task:
        return self.client.task()

    def true_grounding(self, observation_size: tuple[int, int]) -> GroundingResult:
        return self.client.true_grounding(observation_size)

    def true_poses(self) -> PoseResult:
        return self.client.true_poses()

    def verify(self) -> Verification:
        return self.client.verify()

    def identify(self, grounding: GroundingResult) -> dict[str, int | None]:
        return self.client.identify(grounding)

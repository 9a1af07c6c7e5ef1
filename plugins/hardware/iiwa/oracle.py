"""The simulator oracle of an in-process emulated cell: :class:`PyBulletOracle` run on the
emulator's thread (every call goes through :meth:`Plant.call`, between two FRI cycles).

It exists only when the iiwa driver's controller is a Sunrise emulator with the PyBullet plant
in the same process; a real robot has no oracle. A scene reset teleports the simulated arm:
the emulated app then restarts the overlay, and the client rebases on the new ipo position.
"""

from __future__ import annotations

from cell.core.data import GroundingResult, PoseResult, Verification
from cell.core.oracle import SimOracle, Task
from cell.plugins.hardware.iiwa.emulator.plant import PyBulletPlant


class EmulatedCellOracle(SimOracle):
    """Ground truth of the emulator's PyBullet cell."""

    def __init__(self, plant: PyBulletPlant) -> None:
        from cell.plugins.hardware.pybullet.oracle import PyBulletOracle
        self.plant = plant
        self._inner = PyBulletOracle(plant)  # duck-typed: .world, .config, .holding

    def reset(self, seed: int) -> Task:
        def job(p: PyBulletPlant) -> Task:
            task = self._inner.reset(seed)
            p.teleported = True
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

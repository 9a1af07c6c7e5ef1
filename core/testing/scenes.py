"""Rendered scenes with known ground truth for the conformance suites.

:class:`ConformanceScenes` owns a simulated cell: the driver stage of an installed simulation
plugin (default :data:`SIMULATOR`), loaded through the plugin registry, and the oracle its
plugin provides (hook ``cell_make_oracle``). Each
:class:`SceneCase` is one seeded scene: the captured observation, the task and the ground-truth
grounding and poses. Stages that need the oracle (privileged plugins) get it in their context;
:meth:`ConformanceScenes.activate` rebuilds a scene so the oracle's live state matches it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cell.core.data import GroundingResult, Observation, PoseResult
from cell.core.language import SceneBlock
from cell.core.oracle import SimOracle, Task
from cell.core.stages import Driver


@dataclass(frozen=True)
class SceneCase:
    """One scene: ``seed``, ``observation``, ``task``, true ``grounding`` and ``poses``, and
    the block types of target and base."""

    seed: int
    observation: Observation
    task: Task
    grounding: GroundingResult
    poses: PoseResult
    target_type: str
    base_type: str
    blocks: tuple[SceneBlock, ...] = ()
    """Every block of the scene: id, type, colour and centre in the camera frame (m)."""
    boxes: dict[int, np.ndarray] = field(default_factory=dict)
    """Block id → its visible-pixel box (xyxy px) in ``observation``, for the blocks in view."""

    def well_visible(self, min_area_px: float = 900.0, margin_px: float = 4.0) -> list[int]:
        """Ids of the blocks whose visible box has at least ``min_area_px`` and keeps
        ``margin_px`` from every image edge (not cut by the border)."""
        W, H = self.observation.width, self.observation.height
        out = []
        for bid, (x1, y1, x2, y2) in self.boxes.items():
            if (x2 - x1) * (y2 - y1) >= min_area_px and x1 >= margin_px and y1 >= margin_px \
                    and x2 <= W - margin_px and y2 <= H - margin_px:
                out.append(bid)
        return out


SIMULATOR = "pybullet"
"""The simulation plugin the conformance scenes are rendered with by default: any installed
plugin whose driver stage has an oracle (``cell_make_oracle``) listing its blocks and boxes."""


class ConformanceScenes:
    """A simulated cell serving scenes by seed (built lazily, cached)."""

    def __init__(self, seeds: tuple[int, ...] = (101, 102, 103), simulator: str = SIMULATOR) -> None:
        self.seeds = tuple(seeds)
        self.simulator = simulator
        self._driver: Driver | None = None
        self._oracle: SimOracle | None = None
        self._cases: dict[int, SceneCase] = {}
        self._active: int | None = None

    def _ensure(self) -> None:
        if self._driver is None:
            from cell.core.discovery import CellPlugins
            from cell.core.errors import PluginError

            plugins = CellPlugins()
            plugins.load([self.simulator])
            drivers = [e for e in plugins.registry.by_plugin(self.simulator) if e.stage == "driver"]
            if not drivers:
                raise PluginError(f"simulation plugin {self.simulator!r} provides no driver stage",
                                  plugin=self.simulator, stage="driver")
            driver = drivers[0].create()
            if not isinstance(driver, Driver):
                raise PluginError(f"simulation plugin {self.simulator!r}: its driver stage is not a Driver",
                                  plugin=self.simulator, stage="driver")
            driver.setup()
            oracle = plugins.hook.cell_make_oracle(driver=driver)
            if oracle is None:
                driver.close()
                raise PluginError(f"simulation plugin {self.simulator!r} provides no oracle for its driver",
                                  plugin=self.simulator, stage="driver")
            self._driver, self._oracle = driver, oracle

    @property
    def oracle(self) -> SimOracle:
        """The oracle of the cell (for privileged stages' contexts)."""
        self._ensure()
        assert self._oracle is not None
        return self._oracle

    @property
    def driver(self) -> Driver:
        """The simulated driver serving the scenes."""
        self._ensure()
        assert self._driver is not None
        return self._driver

    def activate(self, seed: int) -> SceneCase:
        """Build scene ``seed`` (if it is not the live one) and return its case."""
        oracle, driver = self.oracle, self.driver
        if self._active != seed:
            task = oracle.reset(seed)
            obs = driver.capture()
            if seed not in self._cases:
                blocks = oracle.scene_blocks(obs.camera.T_world_cam)
                types = {b.id: b.type for b in blocks}
                self._cases[seed] = SceneCase(seed, obs, task, oracle.true_grounding((obs.width, obs.height)),
                                              oracle.true_poses(), types[task.target_id],
                                              types[task.base_id], blocks,
                                              {k: np.asarray(v, float) for k, v in oracle.visible_boxes().items()})
            self._active = seed
        return self._cases[seed]

    def cases(self):  # type: ignore[no-untyped-def]
        """Iterate over every scene, activating each just before it is yielded, so the
        oracle's live state is the yielded scene's while the caller uses it."""
        for s in self.seeds:
            yield self.activate(s)

    def first(self) -> SceneCase:
        """The first scene, activated."""
        return self.activate(self.seeds[0])

    def close(self) -> None:
        """Shut the simulated cell down."""
        if self._driver is not None:
            self._driver.close()
            self._driver = None

"""Entry point of the ``lerobot`` plugin (group ``cell.plugins``): every episode, successful or
not, appended to one LeRobot v3.0 dataset as it ends; no stage, no change to the episode.

It finds the driver in the stage context of the driver's steps (``context.extras["driver"]``,
which the ``pybullet`` driver sets), follows its control cycles from the start of each episode
(:class:`~cell.plugins.record.lerobot.sampler.SimSampler`) and appends the frames in
``cell_after_episode`` (:class:`~cell.plugins.record.lerobot.writer.DatasetWriter`). An
observer never breaks an episode: a failure to sample or to write is logged and the episode
goes on.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow  # noqa: F401 - without pyarrow the plugin fails to load, with the command that installs it
import structlog

from cell.core.hookspecs import hookimpl
from cell.plugins.record.lerobot.config import LeRobotConfig

log = structlog.get_logger(__name__)

SUBFOLDER = "lerobot"
"""The dataset's folder inside an episode's output folder when ``lerobot.dir`` is empty."""


class LeRobotRecorder:
    """Samples each episode with a :class:`SimSampler` and appends it with a :class:`DatasetWriter`."""

    def __init__(self) -> None:
        self.config = LeRobotConfig()
        self.driver: Any = None
        self.sampler: Any = None
        self.appended: list[Any] = []
        """The :class:`~cell.plugins.record.lerobot.writer.AppendedEpisode` of each episode
        this process appended."""
        self._path: Path | None = None
        self._warned: set[str] = set()

    def dataset_for(self, out_dir: str | None) -> Path | None:
        """Where this episode is appended (see :class:`LeRobotConfig`), or None."""
        if self.config.dir:
            return Path(self.config.dir)
        if out_dir:
            return Path(out_dir) / SUBFOLDER
        return None

    def _warn_once(self, key: str, message: str, **kw: Any) -> None:
        if key not in self._warned:
            self._warned.add(key)
            log.warning(message, **kw)

    def _start(self) -> None:
        from cell.plugins.record.lerobot.sampler import SimSampler, is_sampleable

        if not is_sampleable(self.driver):
            self._warn_once("driver", "lerobot: the driver reports no control cycles of a simulated cell; "
                                      "nothing is recorded", driver=type(self.driver).__name__)
            return
        try:
            self.sampler = SimSampler(self.driver, fps=self.config.fps, image_scale=self.config.image_scale)
            self.sampler.start()
        except Exception as exc:  # noqa: BLE001 - an observer never breaks the episode
            log.warning("lerobot: sampling not started", error=f"{type(exc).__name__}: {exc}")
            self.sampler = None

    # -- hooks -------------------------------------------------------------------------------
    @hookimpl
    def cell_add_config_sections(self, sections: Any) -> None:
        sections.add("lerobot", LeRobotConfig)

    @hookimpl
    def cell_configure(self, config: dict[str, Any]) -> None:
        cfg = config.get("lerobot")
        if isinstance(cfg, LeRobotConfig):
            self.config = cfg

    @hookimpl
    def cell_before_episode(self, episode: Any) -> None:
        self._stop()
        self._path = self.dataset_for(episode.out_dir)
        if self._path is None:
            self._warn_once("folder", "lerobot: no dataset folder; give the episode an output folder "
                                      "(cell run --out DIR) or set lerobot.dir")
            return
        if self.driver is not None:  # known from an earlier episode: frame 0 is the cell as the episode starts
            self._start()

    @hookimpl
    def cell_before_stage(self, step: str, context: Any) -> None:
        if self._path is None:
            return
        if step == "verify":  # the settling before the measurement is not the episode's motion
            if self.sampler is not None:
                self.sampler.stop()
            return
        driver = getattr(context, "extras", {}).get("driver") if context is not None else None
        if driver is not None and driver is not self.driver:
            self.driver = driver
            self._stop()
        if self.driver is not None and self.sampler is None:
            self._start()  # the first driver step: nothing has moved since the episode started

    @hookimpl
    def cell_after_episode(self, episode: Any, result: Any) -> None:
        from cell.plugins.record.lerobot.writer import DatasetWriter, EpisodeOutcome

        path, self._path = self._path, None
        sampler, self.sampler = self.sampler, None
        if path is None:
            return
        if sampler is None:
            if self.driver is None:
                self._warn_once("driver", "lerobot: no driver step named a simulated driver "
                                          "(context.extras['driver']); nothing is recorded")
            return
        frames = sampler.stop()
        if not episode.instruction.strip():
            log.warning("lerobot: an episode without an instruction (its task) is not recorded", seed=episode.seed)
            return
        if sampler.error is not None or len(frames) == 0:
            log.warning("lerobot: episode not recorded", seed=episode.seed, error=sampler.error or "no frames")
            return
        outcome = EpisodeOutcome(success=bool(result.success), seed=result.seed, failure_stage=result.failure_stage,
                                 assembly_error_mm=result.assembly_error_mm, rotation_error_deg=result.rotation_error_deg)
        try:
            writer = DatasetWriter(path, fps=self.config.fps, robot_type=self.config.robot_type, crf=self.config.crf,
                                   keyframe_interval=self.config.keyframe_interval)
            done = writer.append(frames, episode.instruction, outcome)
            self.appended.append(done)
            log.info("lerobot recording", dataset=str(path), episode_index=done.episode_index, frames=done.length,
                     render_s=round(sampler.render_s, 3), append_s=round(done.seconds, 3))
        except Exception as exc:  # noqa: BLE001 - an observer never breaks the episode
            log.error("lerobot: episode not appended", dataset=str(path), seed=episode.seed,
                      error=f"{type(exc).__name__}: {exc}")

    def _stop(self) -> None:
        if self.sampler is not None:
            self.sampler.stop()
            self.sampler = None


recorder = LeRobotRecorder()

"""Entry point of the ``rerun`` plugin (group ``cell.plugins``): a Rerun recording per episode
from the lifecycle hooks; no stage, no change to the episode. An observer never breaks an
episode: a failure to record is logged and the episode goes on."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import rerun  # noqa: F401 - without rerun-sdk the plugin fails to load, with the command that installs it
import structlog

from cell.core.hookspecs import hookimpl
from cell.plugins.record.rerun.config import RerunConfig

log = structlog.get_logger(__name__)


class RerunRecorder:
    """Opens an :class:`~cell.plugins.record.rerun.recorder.EpisodeRecording` per episode."""

    def __init__(self) -> None:
        self.config = RerunConfig()
        self.recording: Any = None
        self.paths: list[Path] = []
        self._warned = False

    def path_for(self, seed: int | None, out_dir: str | None) -> Path | None:
        """Where the recording of this episode goes (see :class:`RerunConfig`), or None."""
        if self.config.dir:
            name = f"episode_{seed:06d}.rrd" if seed is not None else f"episode_{len(self.paths):06d}.rrd"
            return Path(self.config.dir) / name
        if out_dir:
            return Path(out_dir) / "episode.rrd"
        return None

    @hookimpl
    def cell_add_config_sections(self, sections: Any) -> None:
        sections.add("rerun", RerunConfig)

    @hookimpl
    def cell_configure(self, config: dict[str, Any]) -> None:
        cfg = config.get("rerun")
        if isinstance(cfg, RerunConfig):
            self.config = cfg

    @hookimpl
    def cell_before_episode(self, episode: Any) -> None:
        from cell.plugins.record.rerun.recorder import EpisodeRecording

        self.recording = None
        path = self.path_for(episode.seed, episode.out_dir)
        if path is None:
            if not self._warned:
                log.warning("rerun: no folder to record into; give the episode an output folder (cell run --out "
                            "DIR) or set rerun.dir")
                self._warned = True
            return
        try:
            self.recording = EpisodeRecording(path, instruction=episode.instruction, seed=episode.seed,
                                              robot=self.config.robot, plan_period=self.config.plan_period)
            self.paths.append(path)
        except Exception as exc:  # noqa: BLE001 - an observer never breaks the episode
            log.warning("rerun: recording not opened", path=str(path), error=f"{type(exc).__name__}: {exc}")

    @hookimpl
    def cell_after_stage(self, step: str, plugin: str | None, outputs: Any, duration_s: float) -> None:
        if self.recording is not None:
            self._safely(self.recording.on_step_done, step, plugin, outputs, duration_s)

    @hookimpl
    def cell_on_stage_error(self, step: str, plugin: str | None, error: BaseException) -> None:
        if self.recording is not None:
            self._safely(self.recording.on_step_error, step, plugin, error)

    @hookimpl
    def cell_after_episode(self, episode: Any, result: Any) -> None:
        if self.recording is not None:
            rec, self.recording = self.recording, None
            self._safely(rec.on_episode_end, result)
            log.info("rerun recording written", path=str(rec.path))

    def _safely(self, fn: Any, *args: Any) -> None:
        try:
            fn(*args)
        except Exception as exc:  # noqa: BLE001 - an observer never breaks the episode
            log.warning("rerun: event not recorded", event=getattr(fn, "__name__", "?"),
                        error=f"{type(exc).__name__}: {exc}")


recorder = RerunRecorder()

"""Settings of the ``lerobot`` recorder (section ``[lerobot]``; ``--set lerobot.KEY=VALUE``)."""

from __future__ import annotations

from dataclasses import dataclass

from cell.core.errors import ConfigError


@dataclass
class LeRobotConfig:
    """``dir``: the dataset folder every episode is appended to (what ``cell eval episodes``
    needs); empty: ``lerobot/`` in the episode's own output folder (``cell run --out DIR``), and
    no recording for an episode that has none.
    ``fps``: frames per second of simulated time (an integer, as LeRobot's ``info.json`` has it).
    ``image_scale``: size of the wrist image relative to the driver's camera image (0.25 → 160×120
    for the 640×480 default), rounded to even pixel counts (H.264 in yuv420p needs them).
    ``crf``: libx264's constant quality (0 lossless … 51; 23 is its default).
    ``keyframe_interval``: frames between key frames (2, LeRobot's default: any frame is
    decoded from at most one frame before it).
    ``robot_type``: ``info.json``'s ``robot_type``."""

    dir: str = ""
    fps: int = 10
    image_scale: float = 0.25
    crf: int = 23
    keyframe_interval: int = 2
    robot_type: str = "kuka_iiwa14"

    def __post_init__(self) -> None:
        if not 1 <= self.fps <= 1000:
            raise ConfigError(f"lerobot.fps must be an integer in [1, 1000] frames/s, got {self.fps}")
        if not 0 < self.image_scale <= 1:
            raise ConfigError(f"lerobot.image_scale must be in (0, 1], got {self.image_scale}")
        if not 0 <= self.crf <= 51:
            raise ConfigError(f"lerobot.crf must be in [0, 51], got {self.crf}")
        if not 1 <= self.keyframe_interval <= 1000:
            raise ConfigError(f"lerobot.keyframe_interval must be in [1, 1000] frames, got {self.keyframe_interval}")
        if not self.robot_type.strip():
            raise ConfigError("lerobot.robot_type must not be empty")
        if self.dir:
            from cell.plugins.record.lerobot.layout import check_dataset_folder

            check_dataset_folder(self.dir, fps=self.fps)

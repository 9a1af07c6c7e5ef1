"""Settings of the ``rerun`` recorder (section ``[rerun]``; ``--set rerun.KEY=VALUE``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class RerunConfig:
    """``dir``: folder for the recordings, one ``episode_<seed>.rrd`` per episode (what
    ``cell eval episodes`` needs); empty: ``episode.rrd`` in the episode's own output folder
    (``cell run --out DIR``), and no recording for an episode that has none.
    ``robot``: include the robot model (URDF geometry, about 1 MB) and its planned motion.
    ``plan_period``: spacing (s) of the logged samples of the planned trajectory."""

    dir: str = ""
    robot: bool = True
    plan_period: float = 0.02

    def __post_init__(self) -> None:
        from cell.core.errors import ConfigError

        if not self.plan_period > 0:
            raise ConfigError(f"rerun.plan_period must be > 0 s, got {self.plan_period}")

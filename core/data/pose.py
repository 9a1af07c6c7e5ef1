"""Output of the pose stage: 6D poses in the camera frame (OpenCV axes, metres)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data._check import finite_float
from cell.core.geometry import check_transform


@dataclass(frozen=True)
class PoseResult:
    """``T_cam_target``: the block to pick; ``T_cam_base``: the block to assemble onto;
    ``T_cam_assembly``: where the target's frame must end up. Scores in [0, 1]."""

    T_cam_target: np.ndarray
    T_cam_base: np.ndarray
    T_cam_assembly: np.ndarray
    target_score: float = 1.0
    base_score: float = 1.0
    assembly_score: float = 1.0

    def __post_init__(self) -> None:
        for name in ("T_cam_target", "T_cam_base", "T_cam_assembly"):
            object.__setattr__(self, name, check_transform(getattr(self, name), name))
        for name in ("target_score", "base_score", "assembly_score"):
            object.__setattr__(self, name, finite_float(getattr(self, name), name, lo=0.0, hi=1.0))

    def in_world(self, T_world_cam: np.ndarray) -> dict[str, np.ndarray]:
        """The three poses in the world frame: keys ``T_world_target``, ``T_world_base``,
        ``T_world_assembly``."""
        return {
            "T_world_target": T_world_cam @ self.T_cam_target,
            "T_world_base": T_world_cam @ self.T_cam_base,
            "T_world_assembly": T_world_cam @ self.T_cam_assembly,
        }

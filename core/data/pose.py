"""Output of the pose stage: 6D poses in the camera frame (OpenCV axes, metres)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data._check import finite_float
from cell.core.errors import ValidationError
from cell.core.geometry import check_transform


@dataclass(frozen=True)
class PoseResult:
    """``T_cam_target``: the block to pick; ``T_cam_base``: the block to assemble onto;
    ``T_cam_assembly``: where the target's frame must end up. Scores in [0, 1].
    ``target_type`` / ``base_type``: the block types the estimator used (one of
    :data:`cell.core.blocks.vocabulary.BLOCK_TYPES`), or None when it did not establish them;
    later stages use them when the grounded phrase does not name the type."""

    T_cam_target: np.ndarray
    T_cam_base: np.ndarray
    T_cam_assembly: np.ndarray
    target_score: float = 1.0
    base_score: float = 1.0
    assembly_score: float = 1.0
    target_type: str | None = None
    base_type: str | None = None

    def __post_init__(self) -> None:
        for name in ("T_cam_target", "T_cam_base", "T_cam_assembly"):
            object.__setattr__(self, name, check_transform(getattr(self, name), name))
        from cell.core.blocks.vocabulary import BLOCK_TYPES
        for name in ("target_type", "base_type"):
            v = getattr(self, name)
            if v is not None and v not in BLOCK_TYPES:
                raise ValidationError(f"{name} must be one of {', '.join(BLOCK_TYPES)} or None, got {v!r}",
                                      field=name, value=v)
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

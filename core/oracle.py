"""The simulator oracle: privileged ground truth, kept apart from the driver contract.

Only simulated drivers' plugins provide one (hook ``cell_make_oracle``). Evaluators use it to
score episodes; oracle plugins (``oracle-grounding``, ``oracle-pose``) use it to return ground
truth, as the upper bound when evaluating other stages.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from cell.core.data import GroundingResult, PoseResult, Verification
from cell.core.language import SceneBlock


@dataclass(frozen=True)
class Task:
    """What an episode asks for: the ``instruction`` text, the scene ids of the ``target`` and
    ``base`` blocks, the ``action``, and the character spans of both phrases."""

    instruction: str
    target_id: int
    base_id: int
    action: str
    target_span: tuple[int, int] | None = None
    base_span: tuple[int, int] | None = None
    template_id: str | None = None


class SimOracle(ABC):
    """Ground truth of a simulated cell."""

    @abstractmethod
    def reset(self, seed: int) -> Task:
        """Build the scene for ``seed`` and return its task (same seed → same scene)."""

    @property
    @abstractmethod
    def task(self) -> Task:
        """The current task."""

    @abstractmethod
    def true_grounding(self, observation_size: tuple[int, int]) -> GroundingResult:
        """Ground-truth boxes of target and base in the current camera image."""

    @abstractmethod
    def true_poses(self) -> PoseResult:
        """Ground-truth poses of target, base and assembly in the current camera frame."""

    @abstractmethod
    def verify(self) -> Verification:
        """Measure the episode after release and settling."""

    def choose_target_type(self, block_type: str | None) -> bool:
        """Make the target of the scenes the next :meth:`reset` builds a ``block_type`` block
        (None: the scene's own choice), as Table III's per-type episodes need. Returns whether
        the oracle can do so. Default: it cannot (False)."""
        return False

    def place_calibration_board(self, spec: Any) -> np.ndarray | None:
        """Put a calibration board (``spec``: :class:`cell.core.calibration.charuco.CharucoBoardSpec`)
        where the camera looks, as a person would before a hand-eye calibration; returns its
        true ``T_world_board`` (4×4, m). Default: None (a person places it)."""
        return None

    def true_T_flange_cam(self) -> np.ndarray | None:
        """The true hand-eye transform (4×4, m), for reporting calibration errors. Default: None
        (unknown)."""
        return None

    def visible_boxes(self) -> dict[int, np.ndarray]:
        """Block id → visible-pixel box (xyxy px) in the last capture, for the blocks in view.
        Default: :class:`NotImplementedError` (the conformance scenes need it)."""
        raise NotImplementedError(f"{type(self).__name__} does not report visible boxes")

    def scene_blocks(self, T_world_cam: np.ndarray) -> tuple[SceneBlock, ...]:
        """Every block of the current scene: id, type, colour and centre in the frame of a camera
        at ``T_world_cam`` (4×4, m). Default: :class:`NotImplementedError` (the conformance scenes
        need it)."""
        raise NotImplementedError(f"{type(self).__name__} does not list its blocks")

    def identify(self, grounding: GroundingResult) -> dict[str, int | None]:
        """Scene ids of the blocks the grounding's boxes cover best (``target_id``,
        ``base_id``; None when no block matches). Default: unknown."""
        return {"target_id": None, "base_id": None}

"""Inputs of the grasp and motion stages, bundled so the contracts can grow without breaking
implementations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data.grasp import Grasp
from cell.core.data.grounding import GroundingResult
from cell.core.data.observation import Observation
from cell.core.data.pose import PoseResult
from cell.core.data.robot import JointState
from cell.core.errors import ValidationError


@dataclass(frozen=True)
class GraspRequest:
    """What the grasp stage sees: the observation (for ``T_world_cam``), the grounding (for the
    action) and the estimated poses (camera frame)."""

    observation: Observation
    grounding: GroundingResult
    poses: PoseResult

    @property
    def world_poses(self) -> dict[str, np.ndarray]:
        """``T_world_target``, ``T_world_base``, ``T_world_assembly``."""
        return self.poses.in_world(self.observation.camera.T_world_cam)


@dataclass(frozen=True)
class MotionRequest:
    """What the motion stage sees: the arm's state at planning time, the chosen grasp, and the
    grasp request it came from (poses, action, observation)."""

    joint_state: JointState
    grasp: Grasp
    context: GraspRequest

    def __post_init__(self) -> None:
        if not isinstance(self.grasp, Grasp):
            raise ValidationError("grasp must be a Grasp", field="grasp")

    @property
    def action(self) -> str | None:
        """The assembly action parsed by grounding."""
        return self.context.grounding.action

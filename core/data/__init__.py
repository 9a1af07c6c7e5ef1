"""Immutable data that flows between stages. Construction validates and raises
:class:`cell.core.errors.ValidationError`."""

from cell.core.data.actions import ACTIONS
from cell.core.data.camera import Camera, CameraIntrinsics
from cell.core.data.episode import STAGES, STEPS, EpisodeResult, EpisodeStart, StageRecord, Verification
from cell.core.data.grasp import Grasp
from cell.core.data.grounding import ROLES, GroundedPhrase, GroundingResult
from cell.core.data.observation import Observation
from cell.core.data.pose import PoseResult
from cell.core.data.requests import GraspRequest, MotionRequest
from cell.core.data.robot import JointLimits, JointState
from cell.core.data.trajectory import ContactGuard, GripperCommand, JointTrajectory, MotionPlan, PlanStep

__all__ = [
    "ACTIONS", "Camera", "CameraIntrinsics", "STAGES", "STEPS", "EpisodeResult", "EpisodeStart", "StageRecord",
    "Verification", "Grasp", "ROLES", "GroundedPhrase", "GroundingResult", "Observation",
    "PoseResult", "GraspRequest", "MotionRequest", "JointLimits", "JointState", "GripperCommand",
    "JointTrajectory", "MotionPlan", "PlanStep", "ContactGuard",
]

"""Deliberately defective stages for the conformance suites to catch: each wraps a working
first-party stage and breaks one rule."""

from __future__ import annotations

import numpy as np

from cell.core.data import (Grasp, GroundedPhrase, GroundingResult, JointTrajectory, MotionPlan, PlanStep,
                            PoseResult)
from cell.core.geometry import invert, make_transform
from cell.core.stages import GraspPlanner, MotionPlanner
from cell.plugins.grounding.oracle import OracleGrounder
from cell.plugins.pose.oracle import OraclePose


class BoxOutsideImage(OracleGrounder):
    def ground(self, observation, instruction):
        g = super().ground(observation, instruction)
        far = GroundedPhrase(g.target.box_xyxy + [0, 0, observation.width, 0], 0.9)
        return GroundingResult(far, g.base, g.image_size, g.instruction, g.action)


class AlwaysRefuses(OracleGrounder):
    def ground(self, observation, instruction):
        from cell.core.errors import NothingGrounded
        raise NothingGrounded("refuses every instruction")


class BareExceptionOnEmpty(OracleGrounder):
    def ground(self, observation, instruction):
        if not instruction:
            raise IndexError("list index out of range")
        return super().ground(observation, instruction)


class NanPose(OraclePose):
    def estimate(self, observation, grounding, instruction):
        p = super().estimate(observation, grounding, instruction)
        T = np.array(p.T_cam_target)
        T[1, 3] = np.nan
        return PoseResult(T, p.T_cam_base, p.T_cam_assembly)


class SkewedRotation(OraclePose):
    def estimate(self, observation, grounding, instruction):
        p = super().estimate(observation, grounding, instruction)
        T = np.array(p.T_cam_assembly)
        T[:3, :3] = T[:3, :3] @ np.diag([1.0, 1.0, 1.1])
        return PoseResult(p.T_cam_target, p.T_cam_base, T)


class TopDownGrasp(GraspPlanner):
    """A plain top-down grasp (reference input for motion checks)."""

    def plan_grasp(self, request):
        w = request.world_poses
        T_world_tcp = make_transform(np.diag([1.0, -1.0, -1.0]), w["T_world_target"][:3, 3])
        T_target_tcp = invert(w["T_world_target"]) @ T_world_tcp
        return Grasp(T_world_tcp, T_target_tcp, w["T_world_assembly"] @ T_target_tcp, 0.06)


class PastJointLimits(MotionPlanner):
    """Plans a move that drives joint 4 past its limit."""

    def plan_motion(self, request):
        q0 = request.joint_state.q
        q1 = q0.copy()
        q1[3] = -2.3
        t = np.linspace(0, 6.0, 601)
        s = 0.5 - 0.5 * np.cos(np.pi * t / 6.0)
        sd = 0.5 * np.pi / 6.0 * np.sin(np.pi * t / 6.0)
        sdd = 0.5 * (np.pi / 6.0) ** 2 * np.cos(np.pi * t / 6.0)
        dq = q1 - q0
        tr = JointTrajectory(t, q0 + np.outer(s, dq), np.outer(sd, dq), np.outer(sdd, dq), request.joint_state.names)
        from cell.core.data import GripperCommand
        return MotionPlan((PlanStep("bad", trajectory=tr), PlanStep("close", gripper=GripperCommand(0.0)),
                           PlanStep("open", gripper=GripperCommand(0.1))))

"""Deliberately defective stages for the conformance suites to catch: each wraps a working
first-party stage and breaks one rule."""

from __future__ import annotations

import numpy as np

from cell.core.data import (Grasp, GroundedPhrase, GroundingResult, JointTrajectory, MotionPlan, PlanStep,
                            PoseResult)
from cell.core.geometry import invert, make_transform
from cell.core.stages import GraspPlanner, Grounder, MotionPlanner
from cell.plugins.grounding.mdetr.grounder import MdetrGrounder
from cell.plugins.grounding.oracle import OracleGrounder
from cell.plugins.hardware.pybullet.driver import PyBulletDriver
from cell.plugins.motion.pinocchio.plugin import PinocchioGraspPlanner, PinocchioMotionPlanner
from cell.plugins.pose.lanpose.estimator import LanPoseEstimator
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


class CameraFrameOffsetPose(OraclePose):
    """The true poses moved 3 cm along the camera's x and y axes: the same error in every view,
    so its world poses move with the camera."""

    def estimate(self, observation, grounding, instruction):
        p = super().estimate(observation, grounding, instruction)

        def moved(T):
            M = np.array(T)
            M[:3, 3] += [0.03, 0.03, 0.0]
            return M

        return PoseResult(moved(p.T_cam_target), moved(p.T_cam_base), moved(p.T_cam_assembly),
                          target_type=p.target_type, base_type=p.base_type)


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


class DivesThroughTable(PinocchioMotionPlanner):
    """The shipped pinocchio plan with one more step after the move to the pre-grasp: down to the
    grasp pose 8 cm lower (through the support plane) and back up, a rest-to-rest joint move
    inside the limits, so the safety guard accepts it."""

    def plan_motion(self, request):
        from cell.core.robot.limits import iiwa14_limits
        from cell.core.robot.moves import joint_move

        steps = list(super().plan_motion(request).steps)
        k = next(i for i, s in enumerate(steps) if s.label == "to_pregrasp")
        q_pg = steps[k].trajectory.q[-1]
        T = np.array(request.grasp.T_world_tcp_grasp)
        T[2, 3] -= 0.08
        q_low = self.planning.ik.solve(T, q_pg, name="dive")
        lim = iiwa14_limits()
        down = joint_move(q_pg, q_low, lim, dt=self.config.control_period)
        up = joint_move(q_low, q_pg, lim, dt=self.config.control_period)
        dive = JointTrajectory(np.concatenate([down.t, down.t[-1] + up.t[1:]]), np.vstack([down.q, up.q[1:]]),
                               np.vstack([down.qd, up.qd[1:]]), np.vstack([down.qdd, up.qdd[1:]]), down.joint_names)
        steps.insert(k + 1, PlanStep("dive", trajectory=dive))
        return MotionPlan(tuple(steps))


class SlowPlanner(PinocchioMotionPlanner):
    """The shipped pinocchio plan with every trajectory stretched to ten times its duration: inside
    every limit and as efficient along its path as before, but crawling."""

    def plan_motion(self, request):
        steps = []
        for st in super().plan_motion(request).steps:
            tr = st.trajectory
            if tr is not None:
                tr = JointTrajectory(tr.t * 10.0, tr.q, tr.qd / 10.0, tr.qdd / 100.0, tr.joint_names)
                st = PlanStep(st.label, trajectory=tr)
            steps.append(st)
        return MotionPlan(tuple(steps))


class LanguageBlind(Grounder):
    """Ignores the instruction: two fixed boxes beside the image centre (and it grounds an
    empty instruction happily)."""

    def ground(self, observation, instruction):
        W, H = observation.width, observation.height
        t = GroundedPhrase([W / 2 - 70, H / 2 - 30, W / 2 - 10, H / 2 + 30], 0.9)
        b = GroundedPhrase([W / 2 + 10, H / 2 - 30, W / 2 + 70, H / 2 + 30], 0.9)
        return GroundingResult(t, b, (W, H), instruction, None)


class RoleSwapper(MdetrGrounder):
    """The shipped mdetr grounder with its target and base exchanged."""

    def ground(self, observation, instruction):
        g = super().ground(observation, instruction)
        return GroundingResult(g.base, g.target, g.image_size, g.instruction, g.action)


class BoxIgnoringPose(LanPoseEstimator):
    """The shipped lanpose estimator fed two fixed boxes beside the image centre, whatever the
    grounding says."""

    def estimate(self, observation, grounding, instruction):
        blind = LanguageBlind().ground(observation, instruction)
        g = GroundingResult(blind.target, blind.base, grounding.image_size, grounding.instruction, grounding.action)
        return super().estimate(observation, g, instruction)


class WideGrasp(PinocchioGraspPlanner):
    """The shipped pinocchio grasp opened wider than the 2F-140's stroke."""

    def plan_grasp(self, request):
        from cell.core.robot.gripper import STROKE
        g = super().plan_grasp(request)
        return Grasp(g.T_world_tcp_grasp, g.T_target_tcp, g.T_world_tcp_place, STROKE + 0.03, g.force, g.score)


class UnguardedDriver(PyBulletDriver):
    """The PyBullet driver streaming trajectories without its safety guard."""

    def execute(self, trajectory):
        self.require_ready()
        robot = self.world.robot
        period = self.config.control_period
        n_sub = max(int(round(period / self.config.physics_dt)), 1)
        for t in np.arange(0.0, trajectory.t[-1] + 1e-9, period):
            row = np.array([np.interp(t, trajectory.t, trajectory.q[:, j]) for j in range(trajectory.q.shape[1])])
            robot.step_position_targets(row, n_substeps=n_sub)
        robot.hold()


class WordingBrittle(MdetrGrounder):
    """The shipped mdetr grounder that answers the first instruction it is given for an image,
    and gives target and base the other way round for any other wording of it."""

    def ground(self, observation, instruction):
        g = super().ground(observation, instruction)
        key = hash(observation.rgb.tobytes())
        seen = self.__dict__.setdefault("_first_text", {})
        if seen.setdefault(key, instruction) == instruction:
            return g
        return GroundingResult(g.base, g.target, g.image_size, g.instruction, g.action)


class JitterSensitivePose(LanPoseEstimator):
    """The shipped lanpose estimator with the target moved 3 cm sideways, one way or the other
    by the parity of its box's left edge (px): a pose that jumps with a pixel of box."""

    def estimate(self, observation, grounding, instruction):
        r = super().estimate(observation, grounding, instruction)
        T = np.array(r.T_cam_target)
        T[0, 3] += 0.03 if int(grounding.target.box_xyxy[0]) % 2 else -0.03
        return PoseResult(T, r.T_cam_base, r.T_cam_assembly, target_type=r.target_type, base_type=r.base_type,
                          target_score=r.target_score, base_score=r.base_score, assembly_score=r.assembly_score)


class ConfidentOnEmptyTable(LanPoseEstimator):
    """The shipped lanpose estimator that never refuses a target box: where it would, it answers
    the base's pose for the target with full confidence."""

    def estimate(self, observation, grounding, instruction):
        from cell.core.errors import PoseEstimationFailed
        try:
            return super().estimate(observation, grounding, instruction)
        except PoseEstimationFailed:
            g = GroundingResult(grounding.base, grounding.base, grounding.image_size, grounding.instruction,
                                grounding.action)
            r = super().estimate(observation, g, instruction)
            return PoseResult(r.T_cam_base, r.T_cam_base, r.T_cam_assembly, target_type=r.base_type,
                              base_type=r.base_type, target_score=1.0, base_score=r.base_score,
                              assembly_score=r.assembly_score)


class BelowTheSupport(PinocchioGraspPlanner):
    """The shipped pinocchio grasp with the TCP 5 cm lower: through the surface the target stands on."""

    def plan_grasp(self, request):
        g = super().plan_grasp(request)
        T = np.array(g.T_world_tcp_grasp)
        T[2, 3] -= 0.05
        return Grasp(T, g.T_target_tcp, g.T_world_tcp_place, g.width, g.force, g.score)

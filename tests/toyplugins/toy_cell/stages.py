"""Working toy stages."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data import (
    Grasp, GraspRequest, GripperCommand, GroundedPhrase, GroundingResult, JointLimits, JointState,
    JointTrajectory, MotionPlan, MotionRequest, Observation, PlanStep, PoseResult, Verification,
)
from cell.core.errors import NothingGrounded, SafetyViolation
from cell.core.geometry import invert, make_transform
from cell.core.oracle import SimOracle, Task
from cell.core.stages import Driver, GraspPlanner, Grounder, MotionPlanner, PoseEstimator

from toy_cell.world import HEIGHT, T_WORLD_CAM, ToyScene, render

NAMES = ("j1", "j2")  # a 2-joint Cartesian "arm": q = TCP (x, y) in metres


@dataclass(frozen=True)
class ToyDriverConfig:
    max_speed: float = 1.0
    noise_m: float = 0.0


class ToyDriver(Driver):
    config_cls = ToyDriverConfig
    simulated = True

    def _setup(self, context):
        self.q = np.zeros(2)
        self.scene = ToyScene.sample(0)
        self.holding = False
        self.moves = 0

    @property
    def joint_limits(self) -> JointLimits:
        return JointLimits(NAMES, [-0.3, -0.3], [0.3, 0.3], [self.config.max_speed] * 2, [10.0, 10.0])

    def capture(self) -> Observation:
        self.require_ready()
        return render(self.scene)

    def joint_state(self) -> JointState:
        self.require_ready()
        return JointState(NAMES, self.q.copy(), np.zeros(2))

    def execute(self, trajectory: JointTrajectory) -> None:
        self.require_ready()
        lim = self.joint_limits
        for j, name in enumerate(trajectory.joint_names):
            v = np.abs(trajectory.qd[:, j]).max()
            if v > lim.velocity[j]:
                raise SafetyViolation(f"joint {name} velocity {v:.3f} rad/s exceeds {lim.velocity[j]}",
                                      joint=name, quantity="velocity", value=float(v), limit=float(lim.velocity[j]))
        self.q = trajectory.q[-1].copy()
        self.moves += 1
        if self.holding:
            self.scene.red_xy = self.q.copy()

    def gripper(self, command: GripperCommand) -> bool:
        self.require_ready()
        if command.width < 0.01:
            self.holding = np.linalg.norm(self.q - self.scene.red_xy) < 0.01
        else:
            self.holding = False
        return self.holding

    def stop(self) -> None:
        pass


class ToyOracle(SimOracle):
    def __init__(self, driver: ToyDriver) -> None:
        self.driver = driver
        self._task: Task | None = None

    def reset(self, seed: int) -> Task:
        self.driver.scene = ToyScene.sample(seed)
        self.driver.q = np.zeros(2)
        self.goal = self.driver.scene.blue_xy + np.array([0.03, 0.0])
        text = "put the red square to the right of the blue square"
        self._task = Task(text, 1, 2, "right", (4, 18), (36, 51))
        return self._task

    @property
    def task(self) -> Task:
        assert self._task is not None
        return self._task

    def true_grounding(self, observation_size):
        return ToyGrounder().ground(render(self.driver.scene), self.task.instruction)

    def true_poses(self):
        def pose(xy):
            return invert(T_WORLD_CAM) @ make_transform(None, [xy[0], xy[1], 0.0])
        sc = self.driver.scene
        return PoseResult(pose(sc.red_xy), pose(sc.blue_xy), pose(self.goal))

    def verify(self) -> Verification:
        e = float(np.linalg.norm(self.driver.scene.red_xy - self.goal)) * 1000
        return Verification(success=e < 5.0, assembly_error_mm=e, rotation_error_deg=0.0)


class ToyGrounder(Grounder):
    """Colour thresholding: red = target, blue = base."""

    def ground(self, observation: Observation, instruction: str) -> GroundingResult:
        img = observation.rgb.astype(int)

        def box(ch: int) -> GroundedPhrase:
            other = [c for c in range(3) if c != ch]
            m = (img[..., ch] > 180) & (img[..., other[0]] < 60) & (img[..., other[1]] < 60)
            if not m.any():
                raise NothingGrounded(f"no {'red' if ch == 0 else 'blue'} square in view")
            ys, xs = np.nonzero(m)
            return GroundedPhrase([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], 0.9)

        return GroundingResult(box(0), box(2), (observation.width, observation.height), instruction, "right")


class ToyPose(PoseEstimator):
    """Back-project box centres onto the table plane (known camera height)."""

    def _center(self, obs: Observation, g: GroundedPhrase) -> np.ndarray:
        K = obs.camera.intrinsics
        u = (g.box_xyxy[0] + g.box_xyxy[2]) / 2
        v = (g.box_xyxy[1] + g.box_xyxy[3]) / 2
        return np.array([(u - K.cx) / K.fx * HEIGHT, (v - K.cy) / K.fy * HEIGHT, HEIGHT])

    def estimate(self, observation, grounding, instruction) -> PoseResult:
        t = make_transform(None, self._center(observation, grounding.target))
        b = make_transform(None, self._center(observation, grounding.base))
        # assembly: 3 cm along world +x from the base ("to the right of")
        a = invert(T_WORLD_CAM) @ make_transform(None, [0.03, 0.0, 0.0]) @ T_WORLD_CAM @ b
        return PoseResult(t, b, a)


class ToyGrasp(GraspPlanner):
    def plan_grasp(self, request: GraspRequest) -> Grasp:
        w = request.world_poses
        T_target_tcp = np.eye(4)
        return Grasp(w["T_world_target"] @ T_target_tcp, T_target_tcp, w["T_world_assembly"] @ T_target_tcp, 0.02)


class ToyMotion(MotionPlanner):
    """Straight joint-space lines at constant speed (trapezoid-free, toy)."""

    def _line(self, a: np.ndarray, b: np.ndarray) -> JointTrajectory:
        dist = float(np.abs(b - a).max())
        T = max(dist / 0.5, 0.01)
        t = np.linspace(0.0, T, 11)
        q = a + (b - a) * (t / T)[:, None]
        qd = np.repeat(((b - a) / T)[None], 11, axis=0)
        return JointTrajectory(t, q, qd, np.zeros_like(q), NAMES)

    def plan_motion(self, request: MotionRequest) -> MotionPlan:
        q0 = request.joint_state.q
        g = request.grasp.T_world_tcp_grasp[:2, 3]
        p = request.grasp.T_world_tcp_place[:2, 3]
        return MotionPlan((
            PlanStep("approach", trajectory=self._line(q0, g)),
            PlanStep("close", gripper=GripperCommand(0.0)),
            PlanStep("transfer", trajectory=self._line(g, p)),
            PlanStep("open", gripper=GripperCommand(0.05)),
        ))



"""The simulated cell: one PyBullet client with the robot, the current scene and its task.

:class:`PyBulletWorld` is shared by the driver (which exposes only what a real cell exposes)
and the simulator oracle (privileged ground truth). Nothing else should reach into it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p
import structlog

from cell.core.assembly.catalog import SIDE_ACTIONS
from cell.core.assembly.stability import tips_over
from cell.core.assembly.transforms import plan_assembly
from cell.core.blocks.catalog import get_block
from cell.core.data import CameraIntrinsics
from cell.core.errors import DriverFault
from cell.core.geometry import invert
from cell.core.language import NoUniqueReferenceError, SceneBlock, generate_instruction
from cell.core.oracle import Task
from cell.core.robot import description as desc
from cell.core.robot.limits import iiwa14_limits
from cell.plugins.hardware.pybullet.camera import RGBD, Lighting, render_rgbd
from cell.plugins.hardware.pybullet.robot_sim import PhysicsSettings, RobotSim, pose_to_pybullet
from cell.core.survey import SurveyOptions, ViewDistribution, Workspace, sample_camera_pose, survey_camera_poses
from cell.plugins.hardware.pybullet.scene import BuiltScene, SceneConfig, SceneSpec, build_scene, sample_scene, \
    upright_and_on_plane, workspace_of

log = structlog.get_logger(__name__)

MAX_ATTEMPTS = 25
RESTING_ACTIONS = frozenset(SIDE_ACTIONS) | {"stack"}
"""Actions that leave the target resting on a face (the plane or the base's top), free to tip;
insert and combine hold it in the base's hole or slot."""
MIN_VISIBLE_PX = 250
"""px: a training image's target and base, and any block its instruction names, show at least
this many pixels."""
MIN_VISIBLE_FRACTION = 0.1
"""... and at least this fraction of their full silhouette (BOP's rule for a visible instance):
a sliver of a block at the image edge shows neither its type nor, often, its colour."""
VIEW_TRIES = 40


@dataclass(frozen=True)
class SimTask:
    """The task of the current scene, with privileged extras: the camera pose the task was
    phrased from (``T_world_cam``), the assembly pose ``T_world_assembly`` at reset, and the
    base face used for side actions."""

    task: Task
    T_world_cam: np.ndarray
    T_world_assembly: np.ndarray
    face: str | None


class PyBulletWorld:
    """The physics client, robot, scene and task of a simulated cell."""

    def __init__(self, *, gui: bool = False, intrinsics: CameraIntrinsics, T_flange_cam: np.ndarray | None = None,
                 scene_config: SceneConfig = SceneConfig(), physics_dt: float = 1.0 / 1000.0,
                 survey: SurveyOptions = SurveyOptions(), views: ViewDistribution = ViewDistribution()) -> None:
        self.physics = PhysicsSettings(time_step=physics_dt)
        self.robot = RobotSim(gui=gui, T_flange_cam=T_flange_cam, physics=self.physics)
        self.client = self.robot.client
        floor_col = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.client)
        floor_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[3.0, 3.0, 0.001], visualFramePosition=[0, 0, -0.001],
                                        rgbaColor=[0.55, 0.55, 0.55, 1], physicsClientId=self.client)
        self.floor = p.createMultiBody(0, floor_col, floor_vis, physicsClientId=self.client)
        self.intrinsics = intrinsics
        self.scene_config = scene_config
        self.scene: BuiltScene | None = None
        self.sim_task: SimTask | None = None
        self.last_render: RGBD | None = None
        self.last_render_pose: np.ndarray | None = None
        self._textures: dict[int, int] = {}
        self._limits = iiwa14_limits()
        self.lighting: Lighting | None = None
        """Light used by :meth:`render` (None: PyBullet's default); data generation sets it."""
        self.workspace: Workspace = workspace_of(scene_config)
        """The table rectangle blocks are dropped in; the survey covers it."""
        self.survey_options = survey
        self.views = views
        self.survey_q: list[np.ndarray] = self._solve_survey()
        """Joint positions (rad) of the reachable survey views, in visiting order."""
        if not self.survey_q:
            raise DriverFault("no survey view of the workspace is reachable")

    def close(self) -> None:
        """Disconnect the physics client."""
        self.robot.close()

    # -- rendering ---------------------------------------------------------------------------
    def render(self) -> RGBD:
        """Render from the eye-in-hand camera at the current joint state (FK + hand-eye)."""
        T = self.robot.camera_pose()
        self.last_render = render_rgbd(self.client, T, self.intrinsics, lighting=self.lighting)
        self.last_render_pose = T
        return self.last_render

    # -- scenes ------------------------------------------------------------------------------
    def move_camera_to(self, T_world_cam_goal: np.ndarray, *, tol_m: float = 0.01) -> bool:
        """Put the arm (reset, no motion) where the camera reaches ``T_world_cam_goal``; False
        when no joint configuration within limits gets within ``tol_m`` / ~3°."""
        lim = self._limits
        lo, hi = list(lim.lower + 0.05), list(lim.upper - 0.05)
        rest = list(desc.HOME_Q)
        cam_link = self.robot.link_index[desc.CAMERA]
        pos, quat = pose_to_pybullet(T_world_cam_goal)
        self.robot.reset_joints(desc.HOME_Q)
        n_all = len(self.robot.arm_joints) + len(self.robot.finger_joints)
        for _ in range(4):
            sol = p.calculateInverseKinematics(
                self.robot.body, cam_link, pos, quat, lowerLimits=lo + [0.0] * (n_all - 7),
                upperLimits=hi + [0.07] * (n_all - 7), jointRanges=[h - l for l, h in zip(lo, hi)] + [0.07] * (n_all - 7),
                restPoses=rest + [0.035] * (n_all - 7), maxNumIterations=200, residualThreshold=1e-6,
                physicsClientId=self.client)
            q = np.clip(np.array(sol[:7]), lim.lower + 0.04, lim.upper - 0.04)
            self.robot.reset_joints(q)
        T = self.robot.camera_pose()
        dp = np.linalg.norm(T[:3, 3] - T_world_cam_goal[:3, 3])
        dr = np.arccos(np.clip((np.trace(T[:3, :3].T @ T_world_cam_goal[:3, :3]) - 1) / 2, -1, 1))
        return bool(dp < tol_m and dr < np.deg2rad(3.0))

    def _solve_survey(self) -> list[np.ndarray]:
        qs = []
        for k, T in enumerate(survey_camera_poses(self.workspace, self.survey_options)):
            if self.move_camera_to(T):
                qs.append(self.robot.joint_state().q.copy())
            else:
                log.warning("survey view out of reach; skipped", view=k, eye=np.round(T[:3, 3], 3).tolist())
        self.robot.reset_joints(desc.HOME_Q)
        return qs

    def _visible(self, rgbd: RGBD, body: int) -> int:
        return int(np.count_nonzero(rgbd.segmentation == body))

    def reset(self, seed: int, *, target_type: str | None = None, split: str = "train",
              view_rng: np.random.Generator | None = None) -> SimTask:
        """Build the scene of ``seed`` and its task, and put the camera where it looks from.

        Episodes (``view_rng`` None): the arm goes to the first survey view, chosen without
        the task; the instruction is phrased in that view's camera frame whether or not the
        blocks are in it (all survey views share its orientation). Training images
        (``view_rng`` given): the camera pose is drawn from :attr:`views` over the workspace
        (independent of the task) until target and base are each recognisable in the picture
        (:meth:`recognisable`), and the instruction is phrased in that view, naming as the
        anchor of a spatial relation only blocks the picture shows recognisably: a caption
        describes what its image shows.

        Rejects and resamples (deterministically) layouts where a block did not settle
        upright, no unique referring expression exists, or the target would tip over where the
        task leaves it (:func:`cell.core.assembly.stability.tips_over`: a tongue standing on a
        slope steeper than it can stand on across its thin side). Raises :class:`DriverFault` after
        too many attempts.
        """
        if self.scene is not None:
            self.scene.remove(self.client)
            self.scene = None
        for attempt in range(MAX_ATTEMPTS):
            spec = sample_scene(seed, self.scene_config, target_type=target_type, attempt=attempt)
            self.robot.reset_joints(desc.HOME_Q, 0.14)
            scene = build_scene(self.client, spec, self.scene_config, texture_cache=self._textures,
                                restore_dt=self.physics.time_step)
            ok = upright_and_on_plane(self.client, scene, plane_size=self.scene_config.plane_size)
            shown: set[int] | None = None
            if ok and view_rng is None:
                self.robot.reset_joints(self.survey_q[0])
                self.render()
            elif ok and view_rng is not None:
                shown = self._sampled_view(scene, spec, view_rng)
                ok = shown is not None
            if ok:
                T_world_cam = self.robot.camera_pose()
                T_cam_world = invert(T_world_cam)
                blocks = [SceneBlock(b.id, b.type, b.color, (T_cam_world @ scene.T_world_block(self.client, b.id))[:3, 3])
                          for b in spec.blocks]
                rng = np.random.default_rng([seed, attempt, 7])
                try:
                    ins = generate_instruction(blocks, spec.target_id, spec.base_id, spec.action, rng, split=split,
                                               anchors=shown)
                except NoUniqueReferenceError:
                    ok = False
            if not ok:
                scene.remove(self.client)
                continue
            self.scene = scene
            T_world_base = scene.T_world_block(self.client, spec.base_id)
            plan = plan_assembly(spec.block(spec.base_id).type, spec.block(spec.target_id).type, spec.action,
                                 T_world_base, T_world_cam[:3, 2], cam_right_ref=T_world_cam[:3, 0],
                                 up_ref=spec.T_world_plane[:3, 2])
            if spec.action in RESTING_ACTIONS and tips_over(get_block(spec.block(spec.target_id).type), plan.T_ref_assembly):
                log.debug("task rejected: the target would tip over at its assembly pose", seed=seed, attempt=attempt,
                          target=spec.block(spec.target_id).type, action=spec.action)
                scene.remove(self.client)
                self.scene = None
                continue
            task = Task(ins.text, spec.target_id, spec.base_id, spec.action, ins.target_span, ins.base_span,
                        ins.template_id)
            self.sim_task = SimTask(task, T_world_cam, plan.T_ref_assembly, plan.face)
            self.robot.hold()
            log.debug("scene ready", seed=seed, attempt=attempt, blocks=len(spec.blocks), action=spec.action)
            return self.sim_task
        raise DriverFault(f"could not build a valid scene for seed {seed} in {MAX_ATTEMPTS} attempts")

    def recognisable(self, rgbd: RGBD, scene: BuiltScene) -> set[int]:
        """Ids of the blocks of ``scene`` that the render ``rgbd`` (taken from the current
        camera pose) shows recognisably: at least :data:`MIN_VISIBLE_PX` visible pixels and
        :data:`MIN_VISIBLE_FRACTION` of the block's full silhouette."""
        from cell.core.datagen.annotate import silhouette

        T_cam_world = invert(self.robot.camera_pose())
        K, W, H = self.intrinsics.K, self.intrinsics.width, self.intrinsics.height
        out = set()
        for b in scene.spec.blocks:
            n_vis = self._visible(rgbd, scene.bodies[b.id])
            if n_vis < MIN_VISIBLE_PX:
                continue
            full, _ = silhouette(b.type, T_cam_world @ scene.T_world_block(self.client, b.id), K, W, H, margin=(W, H))
            if n_vis >= MIN_VISIBLE_FRACTION * max(int(np.count_nonzero(full)), 1):
                out.add(b.id)
        return out

    def _sampled_view(self, scene: BuiltScene, spec: SceneSpec, rng: np.random.Generator) -> set[int] | None:
        """Draw camera poses until one is reachable and shows target and base recognisably;
        the ids of the blocks that view shows recognisably (:meth:`recognisable`), or None after
        ``VIEW_TRIES`` draws."""
        for _ in range(VIEW_TRIES):
            if not self.move_camera_to(sample_camera_pose(rng, self.workspace, self.views)):
                continue
            rgbd = self.render()
            shown = self.recognisable(rgbd, scene)
            if spec.target_id in shown and spec.base_id in shown:
                return shown
        return None

    def T_world_assembly_now(self) -> np.ndarray:
        """Where the target belongs given the base's *current* pose (the camera view the task
        was phrased from decides the side for side actions)."""
        assert self.scene is not None and self.sim_task is not None
        spec = self.scene.spec
        T_world_base = self.scene.T_world_block(self.client, spec.base_id)
        cam = self.sim_task.T_world_cam
        return plan_assembly(spec.block(spec.base_id).type, spec.block(spec.target_id).type, spec.action,
                             T_world_base, cam[:3, 2], cam_right_ref=cam[:3, 0],
                             up_ref=spec.T_world_plane[:3, 2]).T_ref_assembly

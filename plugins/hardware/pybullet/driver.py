"""The ``pybullet`` driver: the simulated cell behind the same contract as a real iiwa cell.

It streams joint position commands at the controller period through the shared
:class:`cell.core.safety.SafetyGuard`, drives a 2F-140-like gripper with object detection, and
captures RGB + metric depth from the eye-in-hand camera posed by forward kinematics and the
hand-eye transform. Ground truth is not part of this class: see :mod:`.oracle`.

Set up, it puts itself in its stage context's ``extras["driver"]`` (the context the lifecycle
hooks receive for the driver's steps), so that an observer can subscribe to
:attr:`PyBulletDriver.step_listeners` and read the simulated cell.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import structlog

from cell.core.data import Camera, CameraIntrinsics, GripperCommand, JointLimits, JointState, JointTrajectory, \
    Observation
from cell.core.errors import ConfigError, DriverFault, NotConnected
from cell.core.robot.limits import iiwa14_limits
from cell.core.safety.guard import SafetyGuard
from cell.core.stages import Driver, StageContext
from cell.plugins.hardware.pybullet.scene import SceneConfig

if TYPE_CHECKING:
    from cell.plugins.hardware.pybullet.camera import RGBD
    from cell.plugins.hardware.pybullet.world import PyBulletWorld

log = structlog.get_logger(__name__)


CAPTURE_RENDERERS: tuple[str, ...] = ("tinyrenderer", "blender")
"""What :meth:`PyBulletDriver.capture` can render with (``[pybullet] renderer``)."""

MAX_SCENE_BLOCKS = 12
"""The most blocks a simulated scene is built with (the plane holds no more without piling)."""


@dataclass(frozen=True)
class PyBulletConfig:
    """Options of the ``pybullet`` driver (section ``[pybullet]``).

    ``gui``: open a window (needs a display). ``control_period``: command period (s);
    ``physics_dt``: simulation step (s). ``fx``, ``fy``, ``cx``, ``cy``, ``width``, ``height``:
    colour camera intrinsics (pixels). ``hand_eye``: T_flange_cam as 16 row-major numbers
    (metres), default: the URDF's mount. ``position_margin`` (rad), ``velocity_scale`` and
    ``acceleration_scale`` (fractions): safety guard settings. ``success_threshold_mm``: the
    assembly success criterion; ``settle_time``: s of simulation after release before it is
    measured. ``min_blocks``, ``max_blocks``, ``max_gradient_deg``: scene ranges; ``split``:
    instruction split (``train``, ``held_out`` or ``novel``). ``sensor``: the camera model,
    ``ideal`` (exact depth, render colours) or ``d435i`` (the depth and colour a RealSense D435i
    delivers: noise growing with z², holes, 1 mm units, registration error, colour noise; see
    :mod:`cell.core.sensor`). ``renderer``: how a capture's image is made, ``tinyrenderer``
    (PyBullet's rasteriser, ≈ 60 ms) or ``blender`` (Cycles path tracing of the same blocks,
    table and floor with the photoreal materials and lights of ``cell datagen --renderer
    blender``; needs ``cell-assembly[photoreal]``; ``blender_samples`` paths per pixel,
    ``blender_threads`` CPU threads, 0: Blender's count; ≈ 25 s a 640×480 capture at 16 samples
    on 2 cores). The sensor model applies to either.
    """

    gui: bool = False
    control_period: float = 0.005
    physics_dt: float = 0.001
    fx: float = 610.0
    fy: float = 610.0
    cx: float = 320.0
    cy: float = 240.0
    width: int = 640
    height: int = 480
    hand_eye: tuple[float, ...] | None = None
    position_margin: float = 0.035
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    success_threshold_mm: float = 5.0
    settle_time: float = 1.0
    min_blocks: int = 2
    max_blocks: int = 8
    max_gradient_deg: float = 15.0
    split: str = "train"
    sensor: str = "ideal"
    renderer: str = "tinyrenderer"
    blender_samples: int = 16
    blender_threads: int = 0

    def __post_init__(self) -> None:
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise ConfigError(f"[pybullet] {what}")

        need(self.control_period > 0, f"control_period must be > 0 s, got {self.control_period}")
        need(0 < self.physics_dt <= self.control_period,
             f"physics_dt must be in (0, control_period = {self.control_period}] s, got {self.physics_dt}")
        need(self.fx > 0 and self.fy > 0, f"fx and fy must be > 0 px, got {self.fx}, {self.fy}")
        need(self.width > 0 and self.height > 0, f"width and height must be > 0 px, got {self.width}×{self.height}")
        need(self.position_margin >= 0, f"position_margin must be ≥ 0 rad, got {self.position_margin}")
        for name in ("velocity_scale", "acceleration_scale"):
            v = getattr(self, name)
            need(0 < v <= 1, f"{name} must be in (0, 1] (a fraction of the limits), got {v}")
        need(self.success_threshold_mm > 0, f"success_threshold_mm must be > 0, got {self.success_threshold_mm}")
        need(self.settle_time >= 0, f"settle_time must be ≥ 0 s, got {self.settle_time}")
        need(2 <= self.min_blocks <= self.max_blocks <= MAX_SCENE_BLOCKS,
             f"need 2 ≤ min_blocks ≤ max_blocks ≤ {MAX_SCENE_BLOCKS}, got {self.min_blocks} and {self.max_blocks}")
        need(0 <= self.max_gradient_deg <= 30, f"max_gradient_deg must be in [0, 30], got {self.max_gradient_deg}")
        need(self.split in ("train", "held_out", "novel"), f"split must be train, held_out or novel, got {self.split!r}")
        from cell.core.sensor import SENSORS
        need(self.sensor in SENSORS, f"sensor must be one of {', '.join(SENSORS)}, got {self.sensor!r}")
        need(self.renderer in CAPTURE_RENDERERS,
             f"renderer must be one of {', '.join(CAPTURE_RENDERERS)}, got {self.renderer!r}")
        need(self.blender_samples >= 1, f"blender_samples must be ≥ 1, got {self.blender_samples}")
        need(self.blender_threads >= 0, f"blender_threads must be ≥ 0 (0: Blender's count), got {self.blender_threads}")

    def intrinsics(self) -> CameraIntrinsics:
        """The configured camera intrinsics."""
        return CameraIntrinsics(self.fx, self.fy, self.cx, self.cy, self.width, self.height)

    def T_flange_cam(self) -> np.ndarray | None:
        """The configured hand-eye transform, or None for the default mount."""
        if self.hand_eye is None:
            return None
        if len(self.hand_eye) != 16:
            raise ConfigError(f"[pybullet] hand_eye needs 16 numbers (row-major 4×4), got {len(self.hand_eye)}")
        return np.array(self.hand_eye, dtype=np.float64).reshape(4, 4)

    def scene_config(self) -> SceneConfig:
        """Scene sampling ranges from this config."""
        return SceneConfig(min_blocks=self.min_blocks, max_blocks=self.max_blocks,
                           gradient_deg=(0.0, self.max_gradient_deg))


class PyBulletDriver(Driver[PyBulletConfig]):
    """Simulated KUKA LBR iiwa 14 R820 + Robotiq 2F-140 + eye-in-hand D435i."""

    config_cls = PyBulletConfig
    simulated = True

    def __init__(self, config: PyBulletConfig | None = None) -> None:
        super().__init__(config)
        self.world: PyBulletWorld | None = None
        self._limits = iiwa14_limits()
        self.guard = SafetyGuard(self._limits, position_margin=self.config.position_margin,
                                 velocity_scale=self.config.velocity_scale,
                                 acceleration_scale=self.config.acceleration_scale)
        self._stopped = False
        self.holding = False
        self._captures = 0
        self._capture_scene: object = None
        self._photo: object = None  # the Cycles renderer, made at the first photoreal capture
        self.step_listeners: list = []
        """Callables ``fn(driver)`` run after every control cycle of :meth:`execute`, once per
        control period while the gripper moves and once after each gripper motion (observers
        such as the episode recorders; they must not move the robot)."""
        self.current_step: str | None = None
        """Label of the plan step :meth:`run_plan` is executing (None outside a plan)."""

    def _setup(self, context: StageContext) -> None:
        from cell.plugins.hardware.pybullet.world import PyBulletWorld
        if self.config.control_period < self.config.physics_dt:
            raise ConfigError("[pybullet] control_period must be ≥ physics_dt")
        from cell.core.sensor import SENSORS
        if self.config.sensor not in SENSORS:
            raise ConfigError(f"[pybullet] sensor must be one of {', '.join(SENSORS)}, got {self.config.sensor!r}")
        if self.config.renderer == "blender":  # at set-up: the install command when bpy is missing
            from cell.plugins.hardware.pybullet.datagen.blender.runtime import require_bpy
            require_bpy()
        if self.config.gui and not os.environ.get("DISPLAY"):
            raise DriverFault("the pybullet GUI needs a display (DISPLAY is not set); run headless without --gui")
        self.world = PyBulletWorld(gui=self.config.gui, intrinsics=self.config.intrinsics(),
                                   T_flange_cam=self.config.T_flange_cam(), scene_config=self.config.scene_config(),
                                   physics_dt=self.config.physics_dt)
        # the stage context the lifecycle hooks receive for the driver's steps (survey, capture,
        # execute): observers that sample the simulated cell (the lerobot recorder) find the
        # driver, its world and its step_listeners here
        context.extras["driver"] = self

    def _close(self) -> None:
        if self.world is not None:
            self.world.close()
            self.world = None

    def _require_world(self) -> PyBulletWorld:
        """The simulated cell; :class:`NotConnected` unless :meth:`setup` has built it."""
        self.require_ready()
        if self.world is None:
            raise NotConnected(f"driver {type(self).__name__} has no simulated world; call setup() first")
        return self.world

    @property
    def joint_limits(self) -> JointLimits:
        """The project's iiwa 14 R820 limit table (not the URDF's placeholders)."""
        return self._limits

    def capture(self) -> Observation:
        """Render RGB and metric depth from the camera at its FK pose, through the configured
        sensor model (the ``d435i`` noise and the photoreal render's materials and lights are
        drawn from the scene's seed and the capture's count, so an episode repeats exactly)."""
        world = self._require_world()
        rgbd = world.render()
        if world.last_render_pose is None:  # render() records the pose it rendered from
            raise RuntimeError("the simulated camera rendered without a pose")
        cam = Camera(self.config.intrinsics(), world.last_render_pose)
        rgb, depth = rgbd.rgb, rgbd.depth
        scene = world.scene
        if scene is not self._capture_scene:  # a new scene: its captures count from 0
            self._capture_scene, self._captures = scene, 0
        spec = scene.spec if scene is not None else None
        key = [spec.seed if spec else 0, spec.attempt if spec else 0, self._captures]
        if self.config.renderer == "blender" and scene is not None:
            rgb, depth = self._photoreal(world, rgbd, world.last_render_pose, np.random.default_rng([*key, 0xB1E]))
        if self.config.sensor == "d435i":
            from cell.core.sensor import d435i_color, d435i_depth
            k = self.config.intrinsics()
            rng = np.random.default_rng([*key, 0x435])
            depth = d435i_depth(depth, rng, (k.fx, k.fy, k.cx, k.cy), rgb=rgb)
            rgb = d435i_color(rgb, rng)
        self._captures += 1
        return Observation(rgb=rgb, camera=cam, timestamp=world.robot.sim_time, depth=depth)

    def _photoreal(self, world: PyBulletWorld, rgbd: RGBD, T_world_cam: np.ndarray,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Cycles' RGB and depth (m) of the blocks, table and floor seen from ``T_world_cam``;
        pixels where the rasterised image shows the robot itself (which Cycles does not draw) keep
        the rasteriser's values."""
        from cell.plugins.hardware.pybullet.datagen.blender.scene import photo_scene_from_world
        if self._photo is None:
            from cell.plugins.hardware.pybullet.datagen.blender.renderer import BlenderRenderer
            from cell.plugins.hardware.pybullet.datagen.config import BlenderConfig
            self._photo = BlenderRenderer(BlenderConfig(samples=self.config.blender_samples,
                                                        threads=self.config.blender_threads))
        shot = self._photo.render(photo_scene_from_world(world, T_world_cam), rng)  # type: ignore[attr-defined]
        rgb, depth = shot.rgb.copy(), shot.depth.astype(np.float32, copy=True)
        robot = rgbd.segmentation == world.robot.body
        rgb[robot] = rgbd.rgb[robot]
        depth[robot] = rgbd.depth[robot]
        return rgb, depth

    def survey_views(self) -> list[np.ndarray]:
        """The joint positions (rad) of the workspace survey: a wide view over the table's
        centre, then four closer tiles (:mod:`cell.core.survey`; views out of reach are left
        out). An episode's scene starts with the arm at the first."""
        return [q.copy() for q in self._require_world().survey_q]

    def joint_state(self) -> JointState:
        """Measured arm joints (rad, rad/s)."""
        return self._require_world().robot.joint_state()

    senses_contact = True

    def execute(self, trajectory: JointTrajectory) -> None:
        """Stream ``trajectory`` at ``control_period``; refused before any motion when the
        guard finds a violation (:class:`SafetyViolation` names joint, quantity and value)."""
        self._stream(trajectory, None)

    def execute_guarded(self, trajectory: JointTrajectory, max_force: float) -> tuple[float | None, float]:
        """:meth:`Driver.execute_guarded` with the simulated wrist force sensor (the reaction
        at the flange joint; its change from the step's start, magnitude, N)."""
        return self._stream(trajectory, float(max_force))

    def _stream(self, trajectory: JointTrajectory, max_force: float | None) -> tuple[float | None, float]:
        robot = self._require_world().robot
        q_meas = robot.joint_state().q
        period = self.config.control_period
        stream = self.guard.check_trajectory(trajectory, dt=period, q_start=q_meas)
        n_sub = max(int(round(period / self.config.physics_dt)), 1)
        self._stopped = False
        prev = np.array(robot.commanded_q)
        f0 = robot.wrist_force() if max_force is not None else None
        felt, stop = 0.0, None
        for k, row in enumerate(stream):
            if self._stopped:
                break
            self.guard.check_command(row, prev, period)
            robot.step_position_targets(row, n_substeps=n_sub)
            prev = row
            for fn in self.step_listeners:
                fn(self)
            if f0 is not None:
                felt = max(felt, float(np.linalg.norm(robot.wrist_force() - f0)))
                if felt > max_force:  # type: ignore[operator]
                    stop = k * period
                    break
        # a guarded stop holds where the arm is, not where the stream meant it to be (inside
        # the obstacle): the contact force does not keep building while it holds
        robot.hold(robot.joint_state().q if stop is not None else None)
        robot.step(n_sub * 4)
        return stop, felt

    def gripper(self, command: GripperCommand) -> bool:
        """Move the fingers; True when they stopped on an object."""
        robot = self._require_world().robot
        n_sub = max(int(round(self.config.control_period / self.config.physics_dt)), 1)
        steps = 0

        def cycle() -> None:  # the listeners once per control period, as while executing
            nonlocal steps
            steps += 1
            if steps % n_sub == 0:
                for fn in self.step_listeners:
                    fn(self)

        res = robot.move_gripper(command.width, command.speed, command.force,
                                 on_step=cycle if self.step_listeners else None)
        self.holding = bool(res.object_detected)
        for fn in self.step_listeners:
            fn(self)
        if command.width < robot.gripper_width() - 0.02 and res.status == "timeout":
            raise DriverFault(f"gripper did not reach {command.width * 1000:.0f} mm (status {res.status})")
        return self.holding

    def run_plan(self, plan) -> None:  # type: ignore[no-untyped-def]
        """:meth:`Driver.run_plan`, keeping :attr:`current_step` on the step being executed."""
        from cell.core.robot.plan_run import run_plan

        def on_step(label: str) -> None:
            self.current_step = label

        try:
            run_plan(self, plan, on_step)
        finally:
            self.current_step = None

    def stop(self) -> None:
        """Stop streaming and hold the last command."""
        self._stopped = True
        if self.world is not None:
            self.world.robot.hold()

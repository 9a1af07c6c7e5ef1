"""The simulator oracle of the ``pybullet`` driver: privileged ground truth of the current
scene, used by evaluators and by the ``oracle-grounding`` / ``oracle-pose`` plugins."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from cell.core.data import GroundedPhrase, GroundingResult, PoseResult, Verification
from cell.core.data.grounding import box_iou
from cell.core.errors import VerificationError
from cell.core.geometry import invert, rotation_distance
from cell.core.language import SceneBlock
from cell.core.oracle import SimOracle, Task
from cell.plugins.hardware.pybullet.driver import PyBulletConfig

if TYPE_CHECKING:
    from cell.plugins.hardware.pybullet.world import PyBulletWorld


def _box_of(mask: np.ndarray) -> np.ndarray | None:
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return None
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=np.float64)


def symmetric_rotation_error(R_est: np.ndarray, R_true: np.ndarray, symmetries: list[np.ndarray]) -> float:
    """Smallest angle (rad) between ``R_est`` and ``R_true · S`` over the block's symmetries."""
    return min(rotation_distance(R_est, R_true @ S[:3, :3]) for S in symmetries)


class PyBulletCell(Protocol):
    """What the oracle reads of the simulated cell it answers for: a :class:`PyBulletDriver`, or
    the iiwa emulator's PyBullet plant."""

    @property
    def world(self) -> PyBulletWorld | None: ...

    @property
    def config(self) -> PyBulletConfig: ...

    holding: bool


class PyBulletOracle(SimOracle):
    """Ground truth of a :class:`PyBulletDriver`'s world (or of any :class:`PyBulletCell`)."""

    def __init__(self, driver: PyBulletCell, *, target_type: str | None = None) -> None:
        self.driver = driver
        self.target_type = target_type

    @property
    def world(self):  # type: ignore[no-untyped-def]
        if self.driver.world is None:
            raise VerificationError("the pybullet driver is not set up")
        return self.driver.world

    def choose_target_type(self, block_type: str | None) -> bool:
        """See :meth:`SimOracle.choose_target_type`: the world samples its scenes around it."""
        self.target_type = block_type
        return True

    def reset(self, seed: int) -> Task:
        """Build scene ``seed`` (the arm goes to the scene's look pose) and return its task."""
        st = self.world.reset(seed, target_type=self.target_type, split=self.driver.config.split)
        self.driver.holding = False
        return st.task

    @property
    def task(self) -> Task:
        if self.world.sim_task is None:
            raise VerificationError("no scene has been built yet")
        return self.world.sim_task.task

    def visible_boxes(self) -> dict[int, np.ndarray]:
        """Block id → visible-pixel box (xyxy px) in the last capture, for the blocks in view."""
        w = self.world
        if w.last_render is None:
            w.render()
        seg = w.last_render.segmentation
        out = {}
        for bid, body in w.scene.bodies.items():
            box = _box_of(seg == body)
            if box is not None:
                out[bid] = box
        return out

    def scene_blocks(self, T_world_cam: np.ndarray) -> tuple[SceneBlock, ...]:
        """See :meth:`SimOracle.scene_blocks`: the scene's blocks at their simulated poses."""
        w = self.world
        T_cam_world = invert(np.asarray(T_world_cam, float))
        return tuple(SceneBlock(b.id, b.type, b.color, (T_cam_world @ w.scene.T_world_block(w.client, b.id))[:3, 3])
                     for b in w.scene.spec.blocks)

    def true_grounding(self, observation_size: tuple[int, int]) -> GroundingResult:
        """Visible-pixel boxes of target and base in the last capture, with the task's spans."""
        t = self.task
        boxes = self.visible_boxes()
        if t.target_id not in boxes or t.base_id not in boxes:
            from cell.core.errors import NothingGrounded
            raise NothingGrounded("target or base is not visible in the last capture")
        text = t.instruction

        def phrase(bid: int, span: tuple[int, int] | None) -> GroundedPhrase:
            return GroundedPhrase(boxes[bid], 1.0, text[span[0]:span[1]] if span else "", span)

        return GroundingResult(phrase(t.target_id, t.target_span), phrase(t.base_id, t.base_span),
                               observation_size, text, t.action)

    def true_poses(self) -> PoseResult:
        """Target, base and assembly poses in the frame of the last capture's camera."""
        w = self.world
        T_cam_world = invert(w.last_render_pose if w.last_render_pose is not None else w.robot.camera_pose())
        t = self.task
        spec = w.scene.spec
        return PoseResult(T_cam_world @ w.scene.T_world_block(w.client, t.target_id),
                          T_cam_world @ w.scene.T_world_block(w.client, t.base_id),
                          T_cam_world @ w.T_world_assembly_now(),
                          target_type=spec.block(t.target_id).type, base_type=spec.block(t.base_id).type)

    def verify(self) -> Verification:
        """Let the scene settle ``settle_time`` s, then measure the target against its
        assembly pose: position error (mm) and symmetry-aware rotation error (degrees)."""
        w = self.world
        cfg = self.driver.config
        w.robot.hold()
        w.robot.step(int(round(cfg.settle_time / w.physics.time_step)))
        t = self.task
        T_true = w.T_world_assembly_now()
        T_now = w.scene.T_world_block(w.client, t.target_id)
        pos_mm = float(np.linalg.norm(T_now[:3, 3] - T_true[:3, 3]) * 1000.0)
        syms = w.scene.block_specs[t.target_id].symmetry_transforms(n_continuous=72)
        rot_deg = float(np.degrees(symmetric_rotation_error(T_now[:3, :3], T_true[:3, :3], syms)))
        ok = pos_mm < cfg.success_threshold_mm
        reason = None if ok else f"assembly error {pos_mm:.1f} mm ≥ {cfg.success_threshold_mm} mm"
        return Verification(success=ok, assembly_error_mm=pos_mm, rotation_error_deg=rot_deg,
                            details={"reason": reason} if reason else {})

    def identify(self, grounding: GroundingResult) -> dict[str, int | None]:
        """Scene ids of the visible blocks best matching the grounded boxes (IoU ≥ 0.5)."""
        boxes = self.visible_boxes()
        out: dict[str, int | None] = {}
        for role in ("target", "base"):
            b = getattr(grounding, role).box_xyxy
            best = max(boxes.items(), key=lambda kv: box_iou(b, kv[1]), default=None)
            out[f"{role}_id"] = best[0] if best is not None and box_iou(b, best[1]) >= 0.5 else None
        return out

    # --- hand-eye calibration in simulation (set-up and truth; see core/calibration) ---------
    def place_calibration_board(self, spec, height: float = 0.10) -> np.ndarray:  # type: ignore[no-untyped-def, override]
        """Put a ChArUco board (``spec``: :class:`cell.core.calibration.charuco.CharucoBoardSpec`)
        flat on a stand ``height`` m high where the camera currently looks, as a person would
        before a calibration; returns its true ``T_world_board``."""
        from cell.plugins.hardware.pybullet.calib_board import board_pose_in_view, place_board
        T = board_pose_in_view(self.world.robot.camera_pose(), spec, height)
        place_board(self.world.client, spec, T, stand_height=height)
        return T

    def true_T_flange_cam(self) -> np.ndarray:
        """The simulator's true hand-eye transform (4×4, m), for reporting calibration errors."""
        return np.array(self.world.robot.T_flange_cam)

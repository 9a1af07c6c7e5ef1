"""Episode video recorder: ``cell run --record FILE.mp4``.

:class:`EpisodeRecorder` is an observer of the cell lifecycle hooks (``cell_before_episode``,
``cell_before_stage``, ``cell_after_stage``, ``cell_on_stage_error``, ``cell_after_episode``),
registered with the session's plugin manager under the name ``record``. It writes one H.264
MP4 (:class:`cell.core.video.H264Writer`: plays in browsers and on GitHub) whose frames show,
side by side, the eye-in-hand camera and a third-person view, with the instruction above and
the current stage (and, while executing, the plan step and the simulated time) below. From the
grounding until the arm moves, the eye-in-hand panel shows what the stages found: the grounded
boxes with their phrases (target green, base blue), the estimated poses of target and base as
axes, and the assembly pose (where the target must end up) in yellow.

Where the frames come from:

* **pybullet driver**: during ``execute`` the driver calls the recorder after each control
  cycle (:attr:`PyBulletDriver.step_listeners`); every ``period`` s of *simulated* time the
  recorder renders the eye-in-hand camera at its FK pose and a fixed third-person camera aimed
  at the target and base (downscaled by ``scale``, TinyRenderer). The render leaves the
  driver's last capture untouched.
* **other drivers** (a real cell): only the eye-in-hand images the pipeline captured; the
  third-person panel says that no view is available. Nothing is rendered during execution.

Every non-execute step adds ``hold`` frames of its state, the end adds a result card.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import structlog

from cell.core.data import EpisodeStart
from cell.core.hookspecs import hookimpl

log = structlog.get_logger(__name__)

BAND_TOP = 36
BAND_BOTTOM = 28
AXIS_M = 0.03
"""Length of the drawn pose axes (m)."""
GREEN, BLUE, YELLOW = (80, 220, 80), (255, 140, 40), (0, 220, 255)
"""Target, base and assembly colours (BGR)."""


def _ascii(text: str) -> str:
    return text.encode("ascii", "replace").decode("ascii")


class EpisodeRecorder:
    """Writes an episode video to ``path`` (``.mp4``).

    ``period``: simulated seconds between frames while executing (0.1 s → real-time video at
    ``fps`` = 10). ``scale``: size of each panel relative to the camera image (0.5 → 320×240
    for the D435i default). ``hold``: frames per non-execute step.
    """

    def __init__(self, path: str | Path, *, period: float = 0.1, scale: float = 0.5, fps: float = 10.0,
                 hold: int = 4) -> None:
        self.path = Path(path)
        self.period = float(period)
        self.scale = float(scale)
        self.fps = float(fps)
        self.hold = int(hold)
        self.driver: Any = None
        self.frames = 0
        self._writer: Any = None
        self._size: tuple[int, int] = (320, 240)
        self._instruction = ""
        self._stage = ""
        self._eye: np.ndarray | None = None
        self._T_third: np.ndarray | None = None
        self._last_t = -np.inf
        self._K_capture: np.ndarray | None = None
        self._capture_size: tuple[int, int] | None = None
        self._boxes: list[tuple[np.ndarray, str, tuple[int, int, int]]] = []
        self._poses: list[tuple[np.ndarray, tuple[int, int, int]]] = []
        self._overlay = False

    # -- wiring ------------------------------------------------------------------------------
    def attach(self, pipeline: Any) -> "EpisodeRecorder":
        """Register with ``pipeline.hooks`` (the session's plugin manager) and, for a pybullet
        driver, subscribe to its control cycles."""
        self.driver = pipeline.driver
        if pipeline.hooks is not None and not pipeline.hooks.pm.is_registered(self):
            pipeline.hooks.register("record", self)
        if hasattr(self.driver, "step_listeners") and self._on_cycle not in self.driver.step_listeners:
            self.driver.step_listeners.append(self._on_cycle)
        return self

    def detach(self) -> None:
        """Stop listening to the driver (the hooks stay registered for the session)."""
        if self.driver is not None and hasattr(self.driver, "step_listeners"):
            if self._on_cycle in self.driver.step_listeners:
                self.driver.step_listeners.remove(self._on_cycle)

    @property
    def _world(self) -> Any:
        return getattr(self.driver, "world", None)

    # -- rendering ---------------------------------------------------------------------------
    def _intrinsics(self) -> Any:
        from cell.core.data import CameraIntrinsics

        K = self.driver.config.intrinsics()
        s = self.scale
        return CameraIntrinsics(K.fx * s, K.fy * s, K.cx * s, K.cy * s, int(round(K.width * s)), int(round(K.height * s)))

    def _aim_third_person(self) -> None:
        """A fixed camera beside the robot, looking at the target and base of the task."""
        from cell.core.geometry import look_at

        w = self._world
        self._T_third = None
        if w is None or w.scene is None or w.sim_task is None:
            return
        t = w.sim_task.task
        a = w.scene.T_world_block(w.client, t.target_id)[:3, 3]
        b = w.scene.T_world_block(w.client, t.base_id)[:3, 3]
        look = 0.5 * (a + b) + np.array([-0.12, 0.0, 0.12])
        side = 1.0 if look[1] <= 0 else -1.0          # from the side away from the blocks
        eye = look + np.array([0.38, -0.6 * side, 0.36])
        self._T_third = look_at(eye, look, np.array([0.0, 0.0, -1.0]))

    def _render_views(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        from cell.plugins.hardware.pybullet.camera import render_rgbd

        w = self._world
        if w is None:
            return None, None
        K = self._intrinsics()
        eye = render_rgbd(w.client, w.robot.camera_pose(), K).rgb
        third = render_rgbd(w.client, self._T_third, K).rgb if self._T_third is not None else None
        return eye, third

    def _panel(self, img: np.ndarray | None, label: str) -> np.ndarray:
        import cv2

        W, H = self._size
        out: np.ndarray
        if img is None:
            out = np.full((H, W, 3), 40, np.uint8)
            cv2.putText(out, "no view", (W // 2 - 40, H // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (200, 200, 200), 1,
                        cv2.LINE_AA)
        else:
            out = cv2.resize(np.ascontiguousarray(img[:, :, :3]), (W, H), interpolation=cv2.INTER_AREA)
            out = cv2.cvtColor(out, cv2.COLOR_RGB2BGR)
        cv2.putText(out, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        return out

    def _draw_findings(self, panel: np.ndarray) -> None:
        """Boxes, phrases and pose axes of this episode's stages on the eye-in-hand ``panel``
        (BGR, the capture image scaled to the panel)."""
        import cv2

        if self._capture_size is None:
            return
        W, H = self._size
        sx, sy = W / self._capture_size[0], H / self._capture_size[1]
        for box, phrase, colour in self._boxes:
            x1, y1, x2, y2 = (int(round(v)) for v in np.asarray(box) * [sx, sy, sx, sy])
            cv2.rectangle(panel, (x1, y1), (x2, y2), colour, 2)
            cv2.putText(panel, _ascii(phrase)[:40], (x1, max(y1 - 4, 28)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1,
                        cv2.LINE_AA)
        if self._K_capture is None:
            return
        K = self._K_capture * np.array([[sx], [sy], [1.0]])
        for T, colour in self._poses:
            pts = T[:3, :3] @ (np.vstack([np.zeros(3), np.eye(3) * AXIS_M])).T + T[:3, 3:4]
            if np.any(pts[2] <= 1e-3):
                continue
            uv = (K @ pts)[:2] / pts[2]
            o = tuple(int(round(v)) for v in uv[:, 0])
            for k, axis_colour in enumerate(((0, 0, 255), (0, 255, 0), (255, 0, 0))):  # x red, y green, z blue (BGR)
                cv2.line(panel, o, tuple(int(round(v)) for v in uv[:, k + 1]), axis_colour, 2, cv2.LINE_AA)
            cv2.circle(panel, o, 4, colour, -1, cv2.LINE_AA)

    def _compose(self, eye: np.ndarray | None, third: np.ndarray | None, status: str) -> np.ndarray:
        import cv2

        W, H = self._size
        frame = np.zeros((BAND_TOP + H + BAND_BOTTOM, 2 * W, 3), np.uint8)
        left = self._panel(eye, "eye-in-hand")
        if self._overlay and eye is not None:
            self._draw_findings(left)
        frame[BAND_TOP:BAND_TOP + H, :W] = left
        frame[BAND_TOP:BAND_TOP + H, W:] = self._panel(third, "third person")
        text = _ascii(self._instruction)
        max_chars = max(int(2 * W / 8.5), 20)
        lines = [text[:max_chars], text[max_chars:2 * max_chars]]
        for i, line in enumerate(l for l in lines if l):
            cv2.putText(frame, line, (6, 15 + 16 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.putText(frame, _ascii(status), (6, BAND_TOP + H + 19), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (90, 220, 255), 1,
                    cv2.LINE_AA)
        return frame

    def _write(self, frame: np.ndarray, n: int = 1) -> None:
        if self._writer is None:
            return
        for _ in range(max(int(n), 1)):
            self._writer.write(frame)
            self.frames += 1

    def _snapshot(self, status: str, n: int = 1) -> None:
        eye, third = self._render_views()
        self._write(self._compose(eye if eye is not None else self._eye, third, status), n)

    # -- driver callback ---------------------------------------------------------------------
    def _on_cycle(self, driver: Any) -> None:
        if self._writer is None:
            return
        t = driver.world.robot.sim_time
        if t - self._last_t < self.period - 1e-9:
            return
        self._last_t = t
        try:
            self._snapshot(f"{self._stage}: {driver.current_step or ''}   t = {t:6.2f} s (sim)")
        except Exception as exc:  # noqa: BLE001 - an observer never breaks the episode
            log.warning("recorder frame failed", error=f"{type(exc).__name__}: {exc}")

    # -- hooks -------------------------------------------------------------------------------
    @hookimpl
    def cell_before_episode(self, episode: EpisodeStart) -> None:
        """Open the video file and aim the third-person camera."""
        from cell.core.video import H264Writer

        if self.driver is not None and hasattr(self.driver, "config"):
            K = self._intrinsics()
            self._size = (K.width, K.height)
        self._instruction = episode.instruction
        self._stage = "start"
        self._eye = None
        self._last_t = -np.inf
        self.frames = 0
        self._boxes, self._poses, self._overlay = [], [], False
        try:
            self._writer = H264Writer(self.path, self.fps, bgr=True)
        except Exception as exc:  # noqa: BLE001 - an observer never breaks the episode
            log.warning("recorder could not open the video file", path=str(self.path), error=str(exc))
            self._writer = None
            return
        self._aim_third_person()
        self._snapshot("start", self.hold)

    @hookimpl
    def cell_before_stage(self, step: str, plugin: str | None) -> None:
        """Remember the step (shown in the status line)."""
        self._stage = step if plugin is None else f"{step} ({plugin})"
        if step in ("execute", "survey", "capture"):  # the arm moves or looks again: the findings are gone
            self._overlay = False
        if step == "execute":
            self._last_t = -np.inf

    @hookimpl
    def cell_after_stage(self, step: str, plugin: str | None, outputs: Any, duration_s: float) -> None:
        """A few frames after each non-execute step; the captured image becomes the
        eye-in-hand panel for drivers that are not rendered."""
        if self._writer is None:
            return
        if step == "capture" and getattr(outputs, "rgb", None) is not None:
            self._eye = np.asarray(outputs.rgb)
            cam = getattr(outputs, "camera", None)
            if cam is not None:
                self._K_capture = np.asarray(cam.intrinsics.K, float)
                self._capture_size = (int(cam.intrinsics.width), int(cam.intrinsics.height))
            self._boxes, self._poses = [], []
        if step == "grounding" and getattr(outputs, "target", None) is not None:
            self._boxes = [(np.asarray(outputs.target.box_xyxy, float), outputs.target.phrase or "target", GREEN),
                           (np.asarray(outputs.base.box_xyxy, float), outputs.base.phrase or "base", BLUE)]
            self._overlay = True
        if step == "pose" and getattr(outputs, "T_cam_target", None) is not None:
            self._poses = [(np.asarray(outputs.T_cam_target, float), GREEN), (np.asarray(outputs.T_cam_base, float), BLUE),
                           (np.asarray(outputs.T_cam_assembly, float), YELLOW)]
        if step != "execute":
            self._snapshot(f"{step} done ({plugin or 'orchestrator'}, {duration_s * 1000:.0f} ms)", self.hold)

    @hookimpl
    def cell_on_stage_error(self, step: str, error: BaseException) -> None:
        """A frame naming the failing step."""
        if self._writer is not None:
            self._snapshot(f"{step} FAILED: {type(error).__name__}", self.hold)

    @hookimpl
    def cell_after_episode(self, episode: EpisodeStart, result: Any) -> None:
        """A result card, then close the file."""
        if self._writer is None:
            return
        if result.success:
            status = f"SUCCESS  (assembly error {result.assembly_error_mm:.2f} mm)" if result.assembly_error_mm is not None \
                else "SUCCESS"
        else:
            status = f"FAILED at {result.failure_stage}"
            if result.assembly_error_mm is not None:
                status += f" (assembly error {result.assembly_error_mm:.1f} mm)"
        try:
            self._snapshot(status, 2 * int(self.fps))
        finally:
            self._writer.close()
            self._writer = None
            log.info("episode video written", path=str(self.path), frames=self.frames)

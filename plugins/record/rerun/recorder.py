"""One episode as a Rerun recording: what each lifecycle event adds to the ``.rrd`` file.

Entity tree (world frame = the robot's base frame, metres; camera frame OpenCV's, x right,
y down, z forward):

- ``world/robot``: the robot model (URDF geometry; its joints move on the ``plan_time`` timeline);
- ``world/camera``: the camera pose ``T_world_cam`` at capture, with ``image`` (pinhole, RGB),
  ``image/depth`` (metres) and ``image/boxes`` (the grounded target and base, with their
  phrases); ``world/camera/{target,base,assembly}``: the estimated poses ``T_cam_*`` as axes;
- ``world/grasp``, ``world/place``: the TCP at the grasp and at the assembly pose;
- ``joints/<name>``: joint positions (rad) of the planned motion; ``gripper/width`` (m);
- ``episode/instruction``, ``episode/events`` (one line per step, errors included) and
  ``episode/result``.

Timelines: ``episode_time`` (s of wall clock since the episode started) for everything the
episode observed, ``plan_time`` (s along the planned motion, gripper commands included as
steps of ``gripper_pause`` s) for the plan.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import structlog

log = structlog.get_logger(__name__)

AXIS_LENGTH = 0.04
"""Length (m) of the drawn pose axes."""
COLOURS = {"target": (40, 200, 60), "base": (60, 120, 255), "assembly": (250, 200, 30)}
GRIPPER_PAUSE = 0.5
"""Time (s) a gripper command takes on the ``plan_time`` timeline."""


def _axes(rr: Any) -> Any:
    """x (red), y (green), z (blue) arrows of :data:`AXIS_LENGTH` from the entity's origin."""
    return rr.Arrows3D(origins=np.zeros((3, 3)), vectors=np.eye(3) * AXIS_LENGTH,
                       colors=[(230, 40, 40), (40, 200, 40), (40, 80, 230)])


def _transform(rr: Any, T: np.ndarray) -> Any:
    T = np.asarray(T, float)
    return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])


class EpisodeRecording:
    """A Rerun recording of one episode written to ``path`` (``.rrd``), opened on creation.
    Each ``on_*`` method logs one lifecycle event; :meth:`close` flushes the file."""

    def __init__(self, path: Path, *, instruction: str, seed: int | None, robot: bool = True,
                 plan_period: float = 0.02) -> None:
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream("cell", recording_id=f"episode-{seed}" if seed is not None else None)
        self.rec.save(str(self.path))
        self.t0 = time.perf_counter()
        self.plan_period = float(plan_period)
        self.tree: Any = None  # rerun.urdf.UrdfTree once the robot model is logged
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.log("episode/instruction", rr.TextDocument(instruction), static=True)
        if robot:
            self._log_robot()
        self._event(f"episode start (seed {seed})")

    # -- helpers -------------------------------------------------------------------------------
    def _now(self) -> None:
        self.rec.reset_time()  # drop ``plan_time``: what follows happened in the episode, not along the plan
        self.rec.set_time("episode_time", duration=time.perf_counter() - self.t0)

    def _event(self, text: str, level: str = "INFO") -> None:
        self._now()
        self.rec.log("episode/events", self.rr.TextLog(text, level=level))

    def _log_robot(self) -> None:
        from cell.core.robot.description import robot_urdf_path

        try:
            self.tree = self.rr.urdf.UrdfTree.from_file_path(robot_urdf_path(), entity_path_prefix="world/robot")
            self.tree.log_to_recording(self.rec)
        except Exception as exc:  # noqa: BLE001 - the model is a picture; the rest is still recorded
            log.warning("rerun: robot model not recorded", error=f"{type(exc).__name__}: {exc}")
            self.tree = None

    # -- lifecycle events ----------------------------------------------------------------------
    def on_step_done(self, step: str, plugin: str | None, outputs: Any, duration_s: float) -> None:
        """Log what ``step`` produced (observations, boxes, poses, grasp, plan)."""
        rr = self.rr
        self._event(f"{step} done ({plugin or 'orchestrator'}, {duration_s * 1000:.0f} ms)")
        if step == "capture" and getattr(outputs, "rgb", None) is not None:
            cam = outputs.camera
            K = np.asarray(cam.intrinsics.K, float)
            self.rec.log("world/camera", _transform(rr, cam.T_world_cam))
            self.rec.log("world/camera/image", rr.Pinhole(image_from_camera=K,
                                                          resolution=[cam.intrinsics.width, cam.intrinsics.height],
                                                          camera_xyz=rr.ViewCoordinates.RDF))
            self.rec.log("world/camera/image", rr.Image(np.asarray(outputs.rgb)))
            if outputs.depth is not None:
                self.rec.log("world/camera/image/depth", rr.DepthImage(np.asarray(outputs.depth, np.float32), meter=1.0))
            self.rec.log("world/camera/image/boxes", rr.Clear(recursive=False))
        elif step == "grounding" and getattr(outputs, "target", None) is not None:
            boxes = np.stack([np.asarray(outputs.target.box_xyxy, float), np.asarray(outputs.base.box_xyxy, float)])
            labels = [f"target: {outputs.target.phrase or ''} ({outputs.target.score:.2f})",
                      f"base: {outputs.base.phrase or ''} ({outputs.base.score:.2f})"]
            self.rec.log("world/camera/image/boxes", rr.Boxes2D(array=boxes, array_format=rr.Box2DFormat.XYXY,
                                                                labels=labels,
                                                                colors=[COLOURS["target"], COLOURS["base"]]))
            if outputs.action is not None:
                self._event(f"action read: {outputs.action}")
        elif step == "pose" and getattr(outputs, "T_cam_target", None) is not None:
            for name in ("target", "base", "assembly"):
                path = f"world/camera/{name}"
                self.rec.log(path, _transform(rr, getattr(outputs, f"T_cam_{name}")))
                self.rec.log(path, _axes(rr))
            self._event(f"types: target {outputs.target_type}, base {outputs.base_type}")
        elif step == "grasp" and getattr(outputs, "T_world_tcp_grasp", None) is not None:
            for name, T in (("grasp", outputs.T_world_tcp_grasp), ("place", outputs.T_world_tcp_place)):
                self.rec.log(f"world/{name}", _transform(rr, T))
                self.rec.log(f"world/{name}", _axes(rr))
            self._event(f"grasp: width {outputs.width * 1000:.1f} mm, score {outputs.score:.2f}")
        elif step == "motion" and getattr(outputs, "steps", None) is not None:
            self._log_plan(outputs)

    def on_step_error(self, step: str, plugin: str | None, error: BaseException) -> None:
        self._event(f"{step} FAILED ({plugin or 'orchestrator'}): {type(error).__name__}: {error}", level="ERROR")

    def on_episode_end(self, result: Any) -> None:
        """Log the result and close the file."""
        rr = self.rr
        if result.success:
            text = "SUCCESS" + (f" (assembly error {result.assembly_error_mm:.2f} mm)"
                                if result.assembly_error_mm is not None else "")
        else:
            text = f"FAILED at {result.failure_stage}: {result.error or ''}"
        self._event(text, level="INFO" if result.success else "ERROR")
        self.rec.log("episode/result", rr.TextDocument(text), static=True)
        if result.assembly_error_mm is not None:
            self.rec.log("episode/assembly_error_mm", rr.Scalars(float(result.assembly_error_mm)))
        self.close()

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()

    # -- the plan ------------------------------------------------------------------------------
    def _log_plan(self, plan: Any) -> None:
        rr = self.rr
        offset = 0.0
        for step in plan.steps:
            if step.gripper is not None:
                self.rec.set_time("plan_time", duration=offset)
                self.rec.log("gripper/width", rr.Scalars(float(step.gripper.width)))
                self.rec.log("plan/step", rr.TextLog(f"{step.label}: gripper to {step.gripper.width * 1000:.0f} mm"))
                offset += GRIPPER_PAUSE
                continue
            tr = step.trajectory
            t = np.asarray(tr.t, float)
            keep = np.unique(np.concatenate([np.searchsorted(t, np.arange(0.0, t[-1], self.plan_period)), [len(t) - 1]]))
            ts, q = offset + t[keep], np.asarray(tr.q, float)[keep]
            self.rec.set_time("plan_time", duration=offset)
            self.rec.log("plan/step", rr.TextLog(f"{step.label}: {t[-1]:.2f} s"))
            times = [rr.TimeColumn("plan_time", duration=ts)]
            for j, name in enumerate(tr.joint_names):
                self.rec.send_columns(f"joints/{name}", indexes=times, columns=rr.Scalars.columns(scalars=q[:, j]))
                joint = self.tree.get_joint_by_name(name) if self.tree is not None else None
                if joint is not None:
                    self.rec.send_columns(f"world/robot/joints/{name}", indexes=times,
                                          columns=joint.compute_transform_columns(q[:, j], clamp=False))
            offset = float(ts[-1])

"""Sampling a simulated cell at a fixed frame rate of simulated time.

The ``pybullet`` driver calls its :attr:`step_listeners` after every control cycle (5 ms of
simulated time) while it executes a trajectory and while the gripper moves. The sampler
listens: at the first cycle at or after each frame instant ``k / fps`` (s since the episode
started) it reads

- the measured arm joints (rad) and the gripper opening between the pads (m),
- the commands in force: the last streamed joint position command (rad) and the last gripper
  opening command (m),
- the eye-in-hand camera's RGB, rendered at its forward-kinematics pose with the capture's
  lighting at ``image_scale`` of the capture resolution (TinyRenderer, about 18 ms per 160×120
  frame on one CPU core),

so a frame is at most one control period late. Planning and perception take no simulated
time (the arm holds still), and the settling before verification is not part of the episode's
motion, so neither is sampled. Frame instants passed without a cycle (a jump of simulated time)
repeat the last frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import structlog

from cell.core.data import CameraIntrinsics
from cell.plugins.record.lerobot.frames import EpisodeFrames

log = structlog.get_logger(__name__)

EPS_S = 1e-9
"""Slack (s) when comparing simulated time with a frame instant."""


def is_sampleable(driver: Any) -> bool:
    """Whether ``driver`` is a simulated cell the sampler can follow: it has ``step_listeners``
    and a set-up ``world`` with a robot and a camera (the ``pybullet`` driver)."""
    world = getattr(driver, "world", None)
    return (isinstance(getattr(driver, "step_listeners", None), list) and world is not None
            and hasattr(world, "robot") and hasattr(world, "intrinsics") and hasattr(world, "client"))


def wrist_intrinsics(K: CameraIntrinsics, scale: float) -> CameraIntrinsics:
    """``K`` scaled by ``scale`` to even pixel counts (at least 2 × 2), each axis by its own
    exact ratio, so the scaled camera sees the same field of view."""
    w = max(2, 2 * int(round(K.width * scale / 2)))
    h = max(2, 2 * int(round(K.height * scale / 2)))
    sx, sy = w / K.width, h / K.height
    return CameraIntrinsics(K.fx * sx, K.fy * sy, K.cx * sx, K.cy * sy, w, h)


class SimSampler:
    """Frames of one episode from ``driver`` (see :func:`is_sampleable`) at ``fps`` frames per
    simulated second, wrist images at ``image_scale`` of the camera's resolution.
    :meth:`start` takes frame 0 and subscribes to the control cycles; :meth:`stop` unsubscribes
    and returns the frames. A failure while sampling is logged, ends the sampling and is kept in
    :attr:`error` (the episode's recording is then incomplete); it never reaches the driver."""

    def __init__(self, driver: Any, *, fps: int, image_scale: float) -> None:
        if not is_sampleable(driver):
            raise TypeError(f"{type(driver).__name__} is not a simulated cell with step listeners")
        self.driver = driver
        self.fps = int(fps)
        self.K = wrist_intrinsics(driver.world.intrinsics, float(image_scale))
        robot = driver.world.robot
        names = tuple(getattr(getattr(driver, "joint_limits", None), "names", ()) or
                      (f"joint_{i + 1}" for i in range(len(robot.joint_state().q))))
        self.frames = EpisodeFrames(names, fps=self.fps, height=self.K.height, width=self.K.width)
        self.error: str | None = None
        self.render_s = 0.0
        """Wall-clock seconds spent rendering wrist images."""
        self._t0 = 0.0
        self._active = False

    @property
    def active(self) -> bool:
        """True between :meth:`start` and :meth:`stop` while nothing failed."""
        return self._active

    def start(self) -> None:
        """Take frame 0 now and follow the control cycles."""
        self._t0 = float(self.driver.world.robot.sim_time)
        self._active = True
        self._sample(due=1)
        if self._active and self._on_cycle not in self.driver.step_listeners:
            self.driver.step_listeners.append(self._on_cycle)

    def stop(self) -> EpisodeFrames:
        """Stop following the cycles; the frames taken."""
        self._active = False
        if self._on_cycle in self.driver.step_listeners:
            self.driver.step_listeners.remove(self._on_cycle)
        return self.frames

    def _on_cycle(self, driver: Any) -> None:
        if not self._active:
            return
        t = float(driver.world.robot.sim_time) - self._t0
        due = int(np.floor(t * self.fps + EPS_S * self.fps)) + 1 - len(self.frames)
        if due > 0:
            self._sample(due)

    def _sample(self, due: int) -> None:
        import time

        from cell.plugins.hardware.pybullet.camera import render_rgbd

        try:
            world = self.driver.world
            robot = world.robot
            t0 = time.perf_counter()
            rgb = render_rgbd(world.client, robot.camera_pose(), self.K, lighting=getattr(world, "lighting", None)).rgb
            self.render_s += time.perf_counter() - t0
            self.frames.add(robot.joint_state().q, robot.gripper_width(), robot.commanded_q,
                            robot.commanded_gripper_width, rgb)
            for _ in range(due - 1):
                self.frames.repeat_last()
        except Exception as exc:  # noqa: BLE001 - an observer never breaks the episode
            self.error = f"{type(exc).__name__}: {exc}"
            log.warning("lerobot: sampling failed; this episode is not recorded", error=self.error)
            self.stop()

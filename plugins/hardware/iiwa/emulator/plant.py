"""Plants of the Sunrise emulator: what the emulated arm does with the commanded positions.

* :class:`KinematicPlant`: measured q follows the commanded q through a first-order lag
  (time constant ``tau``, s) plus Gaussian noise (``noise``, rad); torques are noise only.
* :class:`PyBulletPlant`: a :class:`PyBulletWorld` (arm, gripper, camera, scene) stepped at
  ``physics_dt`` sub-steps per period; it also provides the simulated gripper and camera: to
  the driver directly (in-process emulator) or, for a separate emulator process, through
  :mod:`.peripherals` (Modbus TCP gripper, sim service).

Everything that touches the simulation runs on the emulator's thread: other threads hand work
over with :meth:`Plant.call`, which the emulator runs between two cycles.
"""

from __future__ import annotations

import queue
from abc import ABC, abstractmethod
import threading
from concurrent.futures import Future
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from cell.core.robot.description import HOME_Q

if TYPE_CHECKING:
    from cell.core.robot.wrench import WristWrench


class Plant(ABC):
    """Interface of an emulated arm; joint values in rad, torques in N·m."""

    n = 7
    teleported: bool = False
    """Set by a plant job that moved the arm without motion (simulation reset)."""

    def __init__(self) -> None:
        self._jobs: "queue.SimpleQueue[tuple[Callable[[Any], Any], Future]]" = queue.SimpleQueue()
        self.thread_id: int | None = None

    @abstractmethod
    def reset(self, q: np.ndarray) -> None:
        """Put the arm at ``q`` (rad) at rest."""

    @abstractmethod
    def step(self, q_cmd: np.ndarray, dt: float) -> None:
        """Advance ``dt`` s towards the commanded positions ``q_cmd`` (rad)."""

    @abstractmethod
    def measured_q(self) -> np.ndarray:
        """Measured joint positions (rad)."""

    def measured_torque(self) -> np.ndarray:
        return np.zeros(self.n)

    def external_torque(self) -> np.ndarray:
        return np.zeros(self.n)

    # --- work handed over from other threads --------------------------------------------------

    def call(self, fn: Callable[[Any], Any], timeout: float = 30.0) -> Any:
        """Run ``fn(self)`` on the emulator thread between two cycles and return its result
        (its exception is re-raised here). Runs inline when called from that thread or when the
        emulator is not running."""
        if self.thread_id is None or self.thread_id == threading.get_ident():
            return fn(self)
        fut: Future = Future()
        self._jobs.put((fn, fut))
        return fut.result(timeout=timeout)

    def run_jobs(self) -> int:
        """Run the queued jobs (emulator thread); returns how many ran."""
        n = 0
        while True:
            try:
                fn, fut = self._jobs.get_nowait()
            except queue.Empty:
                return n
            n += 1
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn(self))
            except BaseException as exc:  # noqa: BLE001 - handed back to the caller
                fut.set_exception(exc)

    def close(self) -> None:
        """Release resources."""


class KinematicPlant(Plant):
    """First-order lag plus noise. ``tau``: time constant (s); ``noise``: standard deviation of
    the measured positions (rad); ``torque_noise``: of the torques (N·m)."""

    def __init__(self, q0: np.ndarray | None = None, *, tau: float = 0.01, noise: float = 1e-5,
                 torque_noise: float = 0.05, seed: int = 0) -> None:
        super().__init__()
        self.tau = float(tau)
        self.noise = float(noise)
        self.torque_noise = float(torque_noise)
        self._rng = np.random.default_rng(seed)
        self._q = np.array(HOME_Q if q0 is None else q0, dtype=np.float64)

    def reset(self, q: np.ndarray) -> None:
        self._q = np.array(q, dtype=np.float64)
        self.teleported = True

    def step(self, q_cmd: np.ndarray, dt: float) -> None:
        a = 1.0 - np.exp(-dt / self.tau) if self.tau > 0 else 1.0
        self._q += a * (np.asarray(q_cmd) - self._q)

    def measured_q(self) -> np.ndarray:
        if self.noise > 0:
            return self._q + self._rng.normal(0.0, self.noise, self.n)
        return self._q.copy()

    def measured_torque(self) -> np.ndarray:
        return self._rng.normal(0.0, self.torque_noise, self.n) if self.torque_noise > 0 else np.zeros(self.n)

    def external_torque(self) -> np.ndarray:
        return self.measured_torque()


class PyBulletPlant(Plant):
    """The simulated cell as the emulator's plant (``world``: a :class:`PyBulletWorld`)."""

    def __init__(self, *, physics_dt: float = 0.001, gui: bool = False, split: str = "train",
                 settle_time: float = 1.0, success_threshold_mm: float = 5.0) -> None:
        super().__init__()
        from cell.plugins.hardware.pybullet.driver import PyBulletConfig
        from cell.plugins.hardware.pybullet.world import PyBulletWorld
        self.config = PyBulletConfig(gui=gui, physics_dt=physics_dt, split=split, settle_time=settle_time,
                                     success_threshold_mm=success_threshold_mm)
        self.world = PyBulletWorld(gui=gui, intrinsics=self.config.intrinsics(),
                                   scene_config=self.config.scene_config(), physics_dt=physics_dt)
        self.world.robot.reset_joints(HOME_Q, 0.14)
        self.world.robot.hold()
        self.physics_dt = physics_dt
        self.holding = False
        self._wrench: "WristWrench | None" = None

    def reset(self, q: np.ndarray) -> None:
        self.world.robot.reset_joints(np.asarray(q))
        self.world.robot.hold()
        self.teleported = True

    def step(self, q_cmd: np.ndarray, dt: float) -> None:
        n = max(int(round(dt / self.physics_dt)), 1)
        self.world.robot.step_position_targets(np.asarray(q_cmd), n_substeps=n)

    def measured_q(self) -> np.ndarray:
        return np.array(self.world.robot.joint_state().q)

    def measured_torque(self) -> np.ndarray:
        return np.array(self.world.robot.joint_torques())

    def external_torque(self) -> np.ndarray:
        """What the iiwa's joint torque sensors report beyond its model: the torques the force
        at the flange causes (the simulated wrist reaction, turned into the world frame,
        through the flange Jacobian; ``cell.core.robot.wrench``). The gripper's own weight
        is part of it, a constant a guarded move's change from its start cancels, as an
        imperfect load model does on the real arm."""
        if self._wrench is None:
            from cell.core.robot.wrench import WristWrench

            self._wrench = WristWrench()
        robot = self.world.robot
        return self._wrench.torques_from_flange_force(robot.joint_state().q, robot.wrist_force())

    def close(self) -> None:
        self.world.close()

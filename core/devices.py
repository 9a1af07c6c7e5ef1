"""Device interfaces a real driver composes: a gripper and an eye-in-hand camera.

A driver (``iiwa``) owns an arm link and, by configuration, one :class:`GripperDevice` (e.g.
the Robotiq 2F-140 over Modbus RTU) and one :class:`CameraDevice` (e.g. a RealSense D435i or a
replayed recording). Devices know nothing about the arm: the driver adds the camera's world pose
from forward kinematics and the hand-eye calibration.

Every device has a dataclass config, ``open`` / ``close`` (idempotent; a device is a context
manager) and :meth:`checks`, the read-only self-test ``cell doctor`` prints. Failures raise the
typed errors below, each saying what to check.

Units: metres, m/s, newtons, seconds; images are RGB uint8 and metric depth (float32, m) aligned
to the colour image; intrinsics follow :class:`cell.core.data.CameraIntrinsics` (pixel origin
at the top-left pixel's corner).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cell.core.data import CameraIntrinsics, GripperCommand
from cell.core.errors import DriverFault, NotConnected


# --- errors -----------------------------------------------------------------------------------


class DeviceNotFound(NotConnected):
    """The device is not there: a serial port that does not exist, no camera on USB, wrong
    serial number. The message names the device, the address tried and what to check."""


class DeviceTimeout(DriverFault):
    """The device did not answer in time (no Modbus reply, no camera frame)."""


class DeviceProtocolError(DriverFault):
    """The device answered with something malformed (CRC error, exception response)."""


class GripperFault(DriverFault):
    """The gripper reports a fault (``code``: the device's fault code, ``description``)."""

    def __init__(self, message: str, *, code: int | None = None, description: str = "") -> None:
        super().__init__(message)
        self.code = code
        self.description = description


class GripperNotActivated(DriverFault):
    """A motion was asked of a gripper that is not activated (or whose activation failed)."""


class CameraNotCalibrated(DriverFault):
    """A capture needs the camera's pose but no hand-eye calibration is configured."""


# --- gripper ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class GripperState:
    """A gripper's status.

    ``activated``: ready to move. ``moving``: a motion is in progress. ``width``: measured
    opening between the pads (m). ``requested_width``: the target the device echoes (m).
    ``contact``: the fingers stopped on something before the target (``"closing"``,
    ``"opening"`` or ``""``). ``fault_code`` (0 = none) and ``fault``: the device's fault and its
    text. ``current``: motor current (A), when the device reports it. ``raw``: device-specific
    fields (register values) for logs.
    """

    activated: bool
    moving: bool
    width: float
    requested_width: float
    contact: str = ""
    fault_code: int = 0
    fault: str = ""
    current: float | None = None
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def object_detected(self) -> bool:
        """True only for an activated, fault-free gripper that stopped on an object while
        closing: a faulted gripper never reports a grasp."""
        return self.activated and self.fault_code == 0 and not self.moving and self.contact == "closing"


class GripperDevice(ABC):
    """A parallel gripper."""

    @abstractmethod
    def open(self) -> None:
        """Connect (no motion). Raises :class:`DeviceNotFound` / :class:`DeviceTimeout`."""

    @abstractmethod
    def close(self) -> None:
        """Disconnect; idempotent."""

    @abstractmethod
    def activate(self, timeout: float | None = None) -> GripperState:
        """Activate (the fingers may move through their stroke) and wait until ready."""

    @abstractmethod
    def state(self) -> GripperState:
        """Read the status (no motion)."""

    @abstractmethod
    def move(self, command: GripperCommand) -> GripperState:
        """Move to ``command.width`` (m) at ``speed`` (m/s) with at most ``force`` (N); block
        until the fingers stop. Raises :class:`GripperFault` when the device reports a fault."""

    @abstractmethod
    def stop(self) -> None:
        """Stop the fingers where they are."""

    def checks(self) -> list["DeviceCheck"]:
        """Read-only self-test for ``cell doctor`` (default: read the state)."""
        try:
            st = self.state()
        except DriverFault as exc:
            return [DeviceCheck("gripper", False, str(exc), "see docs/hardware.md (gripper)")]
        return [DeviceCheck("gripper", st.activated and st.fault_code == 0,
                            f"activated={st.activated} fault={st.fault_code:#04x} {st.fault}".strip(),
                            "" if st.activated else "the driver activates it at setup")]

    def __enter__(self) -> "GripperDevice":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- camera -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraFrame:
    """One frame: ``rgb`` H×W×3 uint8; ``depth`` H×W float32 metres along the optical axis,
    aligned to the colour image (0 = no measurement) or None; ``intrinsics`` of the colour
    image; ``timestamp`` (s, the device's clock: RealSense global time, replay: recorded);
    ``index``: the frame counter."""

    rgb: np.ndarray
    intrinsics: CameraIntrinsics
    timestamp: float
    depth: np.ndarray | None = None
    index: int = 0


class CameraDevice(ABC):
    """An RGB(-D) camera."""

    @abstractmethod
    def open(self) -> None:
        """Start streaming. Raises :class:`DeviceNotFound`."""

    @abstractmethod
    def close(self) -> None:
        """Stop streaming; idempotent."""

    @property
    @abstractmethod
    def intrinsics(self) -> CameraIntrinsics:
        """Colour intrinsics (read from the device or the recording)."""

    @abstractmethod
    def read(self, timeout: float | None = None) -> CameraFrame:
        """The next frame; raises :class:`DeviceTimeout` when none arrives within ``timeout`` s."""

    def checks(self) -> list["DeviceCheck"]:
        """Read-only self-test for ``cell doctor`` (default: read one frame)."""
        try:
            f = self.read()
        except DriverFault as exc:
            return [DeviceCheck("camera", False, str(exc), "see docs/hardware.md (camera)")]
        k = f.intrinsics
        return [DeviceCheck("camera", True, f"{k.width}x{k.height} fx={k.fx:.1f} fy={k.fy:.1f}")]

    def __enter__(self) -> "CameraDevice":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- doctor -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class DeviceCheck:
    """One line of ``cell doctor``: ``name`` (``arm``, ``gripper``, ``camera``,
    ``calibration`` …), ``ok``, what was found (``detail``) and, when not ok, how to fix it."""

    name: str
    ok: bool
    detail: str
    fix: str = ""

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return {"name": self.name, "ok": self.ok, "detail": self.detail, "fix": self.fix}


def check_hand_eye(T_flange_cam: np.ndarray | None, where: str) -> DeviceCheck:
    """The calibration check: ``T_flange_cam`` configured (``where``: the config key, e.g.
    ``[iiwa] hand_eye``) and a proper rigid transform with a plausible offset (< 0.5 m)."""
    fix = f"run `cell calibrate hand-eye --plugins DRIVER` (writes {where})"
    if T_flange_cam is None:
        return DeviceCheck("calibration", False, f"no hand-eye calibration ({where} is not set)", fix)
    T = np.asarray(T_flange_cam, dtype=np.float64)
    if T.shape != (4, 4):
        return DeviceCheck("calibration", False, f"{where} is not a 4x4 transform", fix)
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        return DeviceCheck("calibration", False, f"{where} is not a rigid transform", fix)
    d = float(np.linalg.norm(T[:3, 3]))
    if d > 0.5:
        return DeviceCheck("calibration", False, f"{where} puts the camera {d:.2f} m from the flange", fix)
    return DeviceCheck("calibration", True, f"hand-eye set ({where}; camera {d * 1000:.0f} mm from the flange)")

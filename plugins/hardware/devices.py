"""The devices a real arm driver composes, built from its config: a gripper, a camera and the
hand-eye calibration (lerobot-style: one config dataclass per device).

:func:`gripper_from_config` / :func:`camera_from_config` build the device a ``kind`` names
(``robotiq``; ``realsense`` or ``replay``). :class:`CellDevices` opens them (activating the
gripper), moves the gripper with the "never a grasp while faulted" rule, captures frames,
turns a frame into an :class:`Observation` with ``T_world_cam = T_world_flange ·
T_flange_cam`` (raising :class:`CameraNotCalibrated` without a calibration) and gathers the
``cell doctor`` checks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import structlog

from cell.core.data import Camera, GripperCommand, Observation
from cell.core.devices import CameraDevice, CameraFrame, CameraNotCalibrated, DeviceCheck, GripperDevice, \
    GripperFault, GripperState, check_hand_eye
from cell.core.errors import ConfigError, DriverFault
from cell.core.geometry import check_transform

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

log = structlog.get_logger(__name__)


def parse_tcp_address(text: str, where: str) -> tuple[str, int]:
    """``(host, port)`` from ``"host:port"`` (``[v6]:port`` for IPv6); :class:`ConfigError`
    when malformed."""
    host, sep, port_s = str(text).strip().rpartition(":")
    host = host.strip("[]")
    try:
        port = int(port_s)
    except ValueError:
        port = -1
    if not sep or not host or not 1 <= port <= 65535:
        raise ConfigError(f"{where} must be \"host:port\" (e.g. \"127.0.0.1:1502\"), got {text!r}")
    return host, port


def gripper_from_config(kind: str, *, port: str = "/dev/ttyUSB0", device_id: int = 9, baudrate: int = 115200,
                        timeout: float = 0.2, tcp: str = "", allow_remote: bool = False, retries: int = 2,
                        move_timeout: float = 5.0, where: str = "robotiq_tcp") -> GripperDevice | None:
    """The gripper device of ``kind`` (``robotiq``), or None for any other kind. ``tcp``:
    ``"host:port"`` of a Modbus TCP server (a gateway, or an emulator's simulated 2F-140)
    instead of the serial ``port``; a non-loopback host needs ``allow_remote``."""
    if kind != "robotiq":
        return None
    from cell.plugins.hardware.robotiq import RobotiqConfig, RobotiqGripper
    if tcp:
        host, tcp_port = parse_tcp_address(tcp, where)
        return RobotiqGripper(RobotiqConfig(transport="tcp", host=host, tcp_port=tcp_port, device_id=device_id,
                                            timeout=timeout, retries=retries, move_timeout=move_timeout,
                                            allow_remote=allow_remote))
    return RobotiqGripper(RobotiqConfig(port=port, device_id=device_id, baudrate=baudrate, timeout=timeout,
                                        retries=retries, move_timeout=move_timeout))


def camera_from_config(kind: str, *, serial: str = "", replay_path: str = "", frame_timeout: float = 1.0,
                       width: int = 640, height: int = 480, fps: int = 30) -> CameraDevice | None:
    """The camera device of ``kind`` (``realsense`` or ``replay``), or None for any other kind."""
    if kind == "realsense":
        from cell.plugins.hardware.realsense import RealSenseCamera, RealSenseConfig
        return RealSenseCamera(RealSenseConfig(serial=serial, width=width, height=height, fps=fps,
                                               frame_timeout=frame_timeout))
    if kind == "replay":
        from cell.plugins.hardware.realsense import ReplayCamera, ReplayConfig
        return ReplayCamera(ReplayConfig(path=replay_path, loop=True))
    return None


def hand_eye_matrix(values: tuple[float, ...] | list[float] | None, where: str) -> np.ndarray | None:
    """T_flange_cam (4×4) from 16 row-major numbers, None when unset; :class:`ConfigError`
    for a malformed value."""
    if values is None:
        return None
    if len(values) != 16:
        raise ConfigError(f"{where} needs 16 numbers (row-major 4x4 T_flange_cam, metres), got {len(values)}")
    try:
        return check_transform(np.array(values, dtype=np.float64).reshape(4, 4), "hand_eye", tol=1e-5)
    except Exception as exc:  # noqa: BLE001 - report as a config error
        raise ConfigError(f"{where} is not a rigid transform ({exc}): run `cell calibrate hand-eye` again") from None


@dataclass
class CellDevices:
    """A driver's gripper and camera (either may be None) and its hand-eye ``T_flange_cam``
    (None = uncalibrated). ``where``: the config section named in messages (e.g. ``[iiwa]``)."""

    gripper: GripperDevice | None = None
    camera: CameraDevice | None = None
    T_flange_cam: np.ndarray | None = None
    where: str = "[driver]"
    activate_gripper: bool = True

    def open(self) -> None:
        """Connect the camera and the gripper and activate the gripper (its fingers move once).
        On failure everything opened so far is closed again and the typed error propagates."""
        try:
            if self.camera is not None:
                self.camera.open()
            if self.gripper is not None:
                self.gripper.open()
                if self.activate_gripper:
                    self.gripper.activate()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Close both devices (never raises)."""
        for dev in (self.gripper, self.camera):
            if dev is None:
                continue
            try:
                dev.close()
            except Exception as exc:  # noqa: BLE001
                log.warning("device close failed", device=type(dev).__name__, error=str(exc))

    def grip(self, command: GripperCommand) -> bool:
        """Move the gripper; True only when it stopped on an object while closing without a
        fault (a fault raises :class:`GripperFault`)."""
        if self.gripper is None:
            raise DriverFault(f"no gripper configured ({self.where} gripper)")
        st: GripperState = self.gripper.move(command)
        if st.fault_code:
            raise GripperFault(f"gripper fault {st.fault_code:#04x}: {st.fault}", code=st.fault_code,
                               description=st.fault)
        return st.object_detected

    def capture_image(self, timeout: float | None = None) -> CameraFrame:
        """The next camera frame (no pose; needs no calibration)."""
        if self.camera is None:
            raise DriverFault(f"no camera configured ({self.where} camera)")
        return self.camera.read(timeout)

    def observation(self, frame: CameraFrame, T_world_flange: np.ndarray) -> Observation:
        """``frame`` with the camera pose ``T_world_flange · T_flange_cam``. Raises
        :class:`CameraNotCalibrated` without a hand-eye calibration."""
        if self.T_flange_cam is None:
            raise CameraNotCalibrated(f"the camera has no hand-eye calibration ({self.where} hand_eye is not set): "
                                      f"run `cell calibrate hand-eye --plugins DRIVER` with a ChArUco board in view")
        cam = Camera(frame.intrinsics, np.asarray(T_world_flange) @ self.T_flange_cam)
        return Observation(rgb=frame.rgb, camera=cam, timestamp=frame.timestamp, depth=frame.depth)

    def checks(self) -> list[DeviceCheck]:
        """Doctor checks of the configured devices and the calibration (read-only)."""
        out: list[DeviceCheck] = []
        if self.gripper is not None:
            out += self.gripper.checks()
        if self.camera is not None:
            out += self.camera.checks()
            out.append(check_hand_eye(self.T_flange_cam, f"{self.where} hand_eye"))
        return out


def devices_from_config(cfg: object, where: str, *, activate_gripper: bool = True) -> CellDevices:
    """The :class:`CellDevices` of a driver config with the keys ``gripper`` (kind),
    ``robotiq_port``, ``robotiq_id``, ``robotiq_tcp`` (``"host:port"``: Modbus TCP instead of
    the serial port; non-loopback only with ``real``), ``camera`` (kind), ``realsense_serial``,
    ``replay_path``, ``frame_timeout`` and ``hand_eye`` (16 numbers or None). Kinds this
    module does not build (``emulator``, ``none``) give None devices."""
    g = gripper_from_config(str(getattr(cfg, "gripper", "none")), port=str(getattr(cfg, "robotiq_port", "/dev/ttyUSB0")),
                            device_id=int(getattr(cfg, "robotiq_id", 9)), tcp=str(getattr(cfg, "robotiq_tcp", "")),
                            allow_remote=bool(getattr(cfg, "real", False)), where=f"{where} robotiq_tcp")
    c = camera_from_config(str(getattr(cfg, "camera", "none")), serial=str(getattr(cfg, "realsense_serial", "")),
                           replay_path=str(getattr(cfg, "replay_path", "")),
                           frame_timeout=float(getattr(cfg, "frame_timeout", 1.0)))
    T = hand_eye_matrix(getattr(cfg, "hand_eye", None), f"{where} hand_eye")
    return CellDevices(gripper=g, camera=c, T_flange_cam=T, where=where, activate_gripper=activate_gripper)


_KIN: list = []


def flange_pose(q: np.ndarray) -> np.ndarray:
    """``T_base_flange`` (4×4, m) of the iiwa 14 at measured joints ``q`` (rad), by forward
    kinematics of the project URDF."""
    import pinocchio as pin

    from cell.core.robot.description import FLANGE
    from cell.core.robot.kinematics import load_pinocchio_model
    if not _KIN:
        model = load_pinocchio_model()
        _KIN[:] = [model, model.createData(), model.getFrameId(FLANGE)]
    model, data, fid = _KIN
    pin.framesForwardKinematics(model, data, np.asarray(q, dtype=np.float64))
    return np.array(data.oMf[fid].homogeneous)


def arm_driver_checks(driver_cls: type, cfg: DataclassInstance, where: str) -> list[DeviceCheck]:
    """``cell doctor`` for an arm driver composed with :class:`CellDevices`: the devices are
    opened without activating the gripper (nothing moves) and checked; the arm is connected by
    a second driver instance with no gripper or camera (``dataclasses.replace``) and reports
    its joints and session."""
    import dataclasses

    from cell.core.errors import CellError
    out: list[DeviceCheck] = []
    try:
        devs = devices_from_config(cfg, where, activate_gripper=False)
    except ConfigError as exc:
        return [DeviceCheck("config", False, str(exc), f"fix {where} in the config file")]
    try:
        out += devs.checks()
    finally:
        devs.close()
    kinds = {"gripper": getattr(cfg, "gripper", "none"), "camera": getattr(cfg, "camera", "none")}
    for name, kind in kinds.items():
        if kind == "none":
            out.append(DeviceCheck(name, False, f"no {name} configured ({where} {name} = \"none\")",
                                   f"set {where} {name} (see docs/hardware.md)"))
    arm_only = dataclasses.replace(cfg, **{k: ("none" if v != "emulator" else v) for k, v in kinds.items()})
    drv = driver_cls(arm_only)
    try:
        drv.setup()
        q = drv.joint_state().q
        detail = f"connected; joints {np.round(np.degrees(q), 1).tolist()} deg"
        session = getattr(getattr(drv, "client", None), "session", None)
        if session is not None:
            detail += f"; session {session.state.name}, quality {session.quality.name}"
        out.insert(0, DeviceCheck("arm", True, detail))
    except CellError as exc:
        out.insert(0, DeviceCheck("arm", False, f"{type(exc).__name__}: {exc}",
                                  "check the KONI cable, the FRI app on the smartPAD and [iiwa] host/bind_host/port"))
    finally:
        drv.close()
    return out

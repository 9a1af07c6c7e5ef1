"""Intel RealSense D435i through pyrealsense2, as a :class:`CameraDevice`.

Colour (RGB8) and depth (Z16) are streamed at the same resolution (640×480 by default) and
depth is aligned to the colour image (``rs.align``), so one pixel of both is the same ray and
the colour intrinsics apply to both. Intrinsics are read from the device's colour stream
profile; librealsense puts pixel centres at integer coordinates, so cell's ``cx``/``cy`` are
``ppx + 0.5`` / ``ppy + 0.5``. Timestamps are the frame's timestamp (ms → s) in the device's
time domain (global time when the firmware supports it: host-clock based).

``pyrealsense2`` is imported only when a camera opens; without it, or without a device, the
errors say what to install or check. This module is exercised only on hardware.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import structlog

from cell.core.data import CameraIntrinsics
from cell.core.devices import CameraDevice, CameraFrame, DeviceCheck, DeviceNotFound, DeviceTimeout
from cell.core.errors import ConfigError, NotConnected

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class RealSenseConfig:
    """``serial``: the camera's serial number ("" = the only one connected); ``width`` ×
    ``height`` at ``fps`` for both streams; ``frame_timeout`` (s) per frame; ``warmup_frames``:
    frames dropped after start while auto-exposure settles; ``min_firmware``: oldest firmware
    ``cell doctor`` accepts (dotted version)."""

    serial: str = ""
    width: int = 640
    height: int = 480
    fps: int = 30
    frame_timeout: float = 1.0
    warmup_frames: int = 15
    min_firmware: str = "5.12.0"

    def validate(self) -> None:
        """Raise :class:`ConfigError` for unsupported settings."""
        if (self.width, self.height) not in ((640, 480), (848, 480), (1280, 720), (640, 360), (424, 240)):
            raise ConfigError(f"realsense: {self.width}x{self.height} is not a D435i mode for both colour and depth")
        if self.fps not in (6, 15, 30, 60):
            raise ConfigError(f"realsense: fps {self.fps} not in 6, 15, 30, 60")
        if self.frame_timeout <= 0:
            raise ConfigError("realsense: frame_timeout must be > 0 s")


def _rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise DeviceNotFound(f"RealSense camera: pyrealsense2 is not usable ({exc}); install it with "
                             f"`pip install pyrealsense2` (and libusb-1.0: apt install libusb-1.0-0)") from None
    return rs


def _version(text: str) -> tuple[int, ...]:
    out = []
    for part in text.split("."):
        try:
            out.append(int(part))
        except ValueError:
            break
    return tuple(out)


class RealSenseCamera(CameraDevice):
    """A D435i (or any D4xx) streaming aligned colour + depth."""

    def __init__(self, config: RealSenseConfig | None = None) -> None:
        self.config = config or RealSenseConfig()
        self.config.validate()
        self._pipe = None
        self._align = None
        self._depth_scale = 1e-3
        self._intrinsics: CameraIntrinsics | None = None
        self.distortion: tuple[str, tuple[float, ...]] | None = None
        self.info: dict[str, str] = {}

    def _find_device(self, rs: Any) -> Any:
        devices = list(rs.context().query_devices())
        if not devices:
            raise DeviceNotFound("RealSense camera: no device found: check the USB cable (a USB 3 port and cable are "
                                 "needed for 640x480 colour + depth), run `rs-enumerate-devices`, and on Linux "
                                 "install librealsense's udev rules")
        serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
        if self.config.serial:
            if self.config.serial not in serials:
                raise DeviceNotFound(f"RealSense camera: serial {self.config.serial} not connected (found "
                                     f"{', '.join(serials)}): check the configured serial")
            return devices[serials.index(self.config.serial)]
        if len(devices) > 1:
            raise DeviceNotFound(f"RealSense camera: several devices ({', '.join(serials)}); set the serial")
        return devices[0]

    def open(self) -> None:
        """Start colour + depth streaming and read the intrinsics; drop the warm-up frames."""
        if self._pipe is not None:
            return
        rs = _rs()
        cfg = self.config
        dev = self._find_device(rs)
        for key in ("name", "serial_number", "firmware_version", "usb_type_descriptor",
                    "recommended_firmware_version"):
            try:
                self.info[key] = dev.get_info(getattr(rs.camera_info, key))
            except Exception:  # noqa: BLE001 - not every device reports every field
                pass
        rcfg = rs.config()
        rcfg.enable_device(self.info.get("serial_number", cfg.serial))
        rcfg.enable_stream(rs.stream.color, cfg.width, cfg.height, rs.format.rgb8, cfg.fps)
        rcfg.enable_stream(rs.stream.depth, cfg.width, cfg.height, rs.format.z16, cfg.fps)
        pipe = rs.pipeline()
        try:
            profile = pipe.start(rcfg)
        except RuntimeError as exc:
            raise DeviceNotFound(f"RealSense camera {self.info.get('serial_number', '')}: cannot start "
                                 f"{cfg.width}x{cfg.height}@{cfg.fps} colour + depth ({exc}): is it on USB 3 "
                                 f"(usb type {self.info.get('usb_type_descriptor', '?')}) and not used by another "
                                 f"program?") from None
        self._pipe = pipe
        self._align = rs.align(rs.stream.color)
        self._depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self._intrinsics = CameraIntrinsics(intr.fx, intr.fy, intr.ppx + 0.5, intr.ppy + 0.5, intr.width, intr.height)
        self.distortion = (str(intr.model), tuple(float(c) for c in intr.coeffs))
        if any(abs(c) > 1e-6 for c in self.distortion[1]):
            log.warning("realsense colour stream reports non-zero distortion; cell assumes rectified images",
                        model=self.distortion[0], coeffs=self.distortion[1])
        log.info("realsense started", **self.info, depth_scale=self._depth_scale)
        try:
            for _ in range(cfg.warmup_frames):
                self.read()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Stop streaming. Idempotent."""
        if self._pipe is not None:
            try:
                self._pipe.stop()
            except RuntimeError:
                pass
            self._pipe = None

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Colour intrinsics read from the device (cell pixel convention)."""
        if self._intrinsics is None:
            raise NotConnected("RealSense camera is not open; call open() first")
        return self._intrinsics

    def read(self, timeout: float | None = None) -> CameraFrame:
        """The next aligned colour + depth pair. Raises :class:`DeviceTimeout` when no frame
        arrives within ``timeout`` s (default ``frame_timeout``)."""
        if self._pipe is None:
            raise NotConnected("RealSense camera is not open; call open() first")
        t = self.config.frame_timeout if timeout is None else timeout
        try:
            frames = self._pipe.wait_for_frames(int(t * 1000))
        except RuntimeError as exc:
            raise DeviceTimeout(f"RealSense camera: no frame within {t:.2f} s ({exc}): check the USB 3 connection "
                                f"(a USB 2 link or a hub often drops frames) and that nothing else streams") from None
        aligned = self._align.process(frames)
        color, depth = aligned.get_color_frame(), aligned.get_depth_frame()
        if not color or not depth:
            raise DeviceTimeout("RealSense camera: a frame set without colour or depth arrived")
        rgb = np.asanyarray(color.get_data()).copy()
        d = (np.asanyarray(depth.get_data()).astype(np.float32) * self._depth_scale).astype(np.float32)
        return CameraFrame(rgb=rgb, intrinsics=self.intrinsics, timestamp=color.get_timestamp() * 1e-3, depth=d,
                           index=int(color.get_frame_number()))

    def checks(self) -> list[DeviceCheck]:
        """Reachable, firmware, USB 3, one frame within the timeout."""
        try:
            self.open()
            self.read()
        except (DeviceNotFound, DeviceTimeout) as exc:
            return [DeviceCheck("camera", False, str(exc), "see docs/hardware.md, 'RealSense D435i'")]
        out = [DeviceCheck("camera", True, f"{self.info.get('name', 'RealSense')} {self.info.get('serial_number', '')} "
                                           f"streams {self.config.width}x{self.config.height}")]
        fw = self.info.get("firmware_version", "")
        ok = _version(fw) >= _version(self.config.min_firmware)
        out.append(DeviceCheck("camera firmware", ok, f"firmware {fw or '?'} (recommended "
                                                      f"{self.info.get('recommended_firmware_version', '?')})",
                               "" if ok else "update with `rs-fw-update` or the RealSense Viewer"))
        usb = self.info.get("usb_type_descriptor", "")
        out.append(DeviceCheck("camera usb", usb.startswith("3"), f"USB {usb or '?'}",
                               "" if usb.startswith("3") else "connect it to a USB 3 port with a USB 3 cable"))
        return out

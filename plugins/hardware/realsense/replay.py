"""A replayed camera: frames of a recording folder (:mod:`cell.core.recording`) served as a
:class:`CameraDevice`, for tests and offline runs."""

from __future__ import annotations

from dataclasses import dataclass

from cell.core.data import CameraIntrinsics
from cell.core.devices import CameraDevice, CameraFrame, DeviceCheck, DeviceNotFound, DeviceTimeout
from cell.core.errors import ConfigError, NotConnected
from cell.core.recording import Recording


@dataclass(frozen=True)
class ReplayConfig:
    """``path``: the recording folder; ``loop``: start again after the last frame (else a
    read past the end raises :class:`DeviceTimeout`, as a camera that stopped sending)."""

    path: str = ""
    loop: bool = False


class ReplayCamera(CameraDevice):
    """Serves recorded frames in order, with their recorded intrinsics and timestamps."""

    def __init__(self, config: ReplayConfig) -> None:
        self.config = config
        self._rec: Recording | None = None
        self._next = 0

    def open(self) -> None:
        """Open the recording. Raises :class:`DeviceNotFound` when it is missing or invalid."""
        if self._rec is not None:
            return
        if not self.config.path:
            raise DeviceNotFound("replay camera: no recording folder configured (set the replay path)")
        try:
            self._rec = Recording(self.config.path)
        except ConfigError as exc:
            raise DeviceNotFound(f"replay camera: {exc}") from None
        self._next = 0

    def close(self) -> None:
        """Forget the recording. Idempotent."""
        self._rec = None

    def _require(self) -> Recording:
        if self._rec is None:
            raise NotConnected("replay camera is not open; call open() first")
        return self._rec

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The recorded intrinsics."""
        return self._require().intrinsics

    @property
    def recording(self) -> Recording:
        """The open recording (its frames also carry recorded poses and joints)."""
        return self._require()

    def read(self, timeout: float | None = None) -> CameraFrame:
        """The next recorded frame (``timeout`` is ignored: frames are on disk)."""
        rec = self._require()
        if self._next >= len(rec):
            if not self.config.loop:
                raise DeviceTimeout(f"replay camera: the recording {self.config.path} has ended after {len(rec)} "
                                    f"frames (set loop = true to repeat it)")
            self._next = 0
        f = rec.frame(self._next)
        self._next += 1
        return CameraFrame(rgb=f.rgb, intrinsics=rec.intrinsics, timestamp=f.timestamp, depth=f.depth, index=f.index)

    def checks(self) -> list[DeviceCheck]:
        """The recording opens and its first frame loads."""
        try:
            self.open()
            rec = self._require()
            rec.frame(0)
        except (DeviceNotFound, ConfigError) as exc:
            return [DeviceCheck("camera", False, str(exc), "record one with `cell record-frames`")]
        k = rec.intrinsics
        return [DeviceCheck("camera", True, f"replay of {len(rec)} frames from {self.config.path} "
                                            f"({k.width}x{k.height}, fx={k.fx:.1f})")]

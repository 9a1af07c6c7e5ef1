"""Recorded camera frames on disk: the format ``cell record-frames`` writes and the replay
camera reads.

Layout of a recording folder::

    recording.json            format, source, intrinsics, depth unit, frame list
    000000_rgb.png            colour, 8-bit, RGB (stored as PNG)
    000000_depth.png          depth aligned to colour, 16-bit, value × depth_unit = metres, 0 = none

``recording.json``::

    {"format": "cell-frames/1", "source": "pybullet",
     "intrinsics": {"fx": …, "fy": …, "cx": …, "cy": …, "width": 640, "height": 480},
     "depth_unit": 0.0001,
     "frames": [{"index": 0, "rgb": "000000_rgb.png", "depth": "000000_depth.png",
                 "timestamp": 12.3, "T_world_cam": [16 numbers] | null, "q": [7 numbers] | null}]}

Intrinsics use cell's pixel convention (origin at the top-left pixel's corner). Depth is
quantised to ``depth_unit`` (default 0.1 mm, so the 16-bit range reaches 6.5 m).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from cell.core.data import CameraIntrinsics
from cell.core.errors import ConfigError

FORMAT = "cell-frames/1"
INDEX_FILE = "recording.json"


@dataclass(frozen=True)
class RecordedFrame:
    """One frame read back: ``rgb`` (H×W×3 uint8), ``depth`` (H×W float32 m or None),
    ``timestamp`` (s), ``T_world_cam`` (4×4 or None), joints ``q`` (rad or None)."""

    index: int
    rgb: np.ndarray
    depth: np.ndarray | None
    timestamp: float
    T_world_cam: np.ndarray | None = None
    q: np.ndarray | None = None


class FrameWriter:
    """Writes a recording folder frame by frame; :meth:`close` writes the index (also after
    every frame, so an interrupted recording stays readable)."""

    def __init__(self, folder: str | Path, intrinsics: CameraIntrinsics, *, source: str = "",
                 depth_unit: float = 1e-4) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.intrinsics = intrinsics
        self.depth_unit = float(depth_unit)
        self.source = source
        self.frames: list[dict[str, Any]] = []

    def add(self, rgb: np.ndarray, depth: np.ndarray | None, timestamp: float, *,
            T_world_cam: np.ndarray | None = None, q: np.ndarray | None = None) -> Path:
        """Save one frame (``rgb`` uint8 RGB, ``depth`` metres) and return its colour path."""
        i = len(self.frames)
        k = self.intrinsics
        if rgb.shape[:2] != (k.height, k.width):
            raise ValueError(f"frame is {rgb.shape[1]}x{rgb.shape[0]}, intrinsics are {k.width}x{k.height}")
        rgb_name = f"{i:06d}_rgb.png"
        cv2.imwrite(str(self.folder / rgb_name), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
        entry: dict[str, Any] = {"index": i, "rgb": rgb_name, "depth": None, "timestamp": float(timestamp),
                                 "T_world_cam": None if T_world_cam is None else np.asarray(T_world_cam).reshape(-1).tolist(),
                                 "q": None if q is None else np.asarray(q).reshape(-1).tolist()}
        if depth is not None:
            d = np.round(np.asarray(depth, dtype=np.float64) / self.depth_unit)
            d = np.clip(np.nan_to_num(d, nan=0.0), 0, 65535).astype(np.uint16)
            entry["depth"] = f"{i:06d}_depth.png"
            cv2.imwrite(str(self.folder / entry["depth"]), d)
        self.frames.append(entry)
        self._write_index()
        return self.folder / rgb_name

    def _write_index(self) -> None:
        k = self.intrinsics
        doc = {"format": FORMAT, "source": self.source,
               "intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height},
               "depth_unit": self.depth_unit, "frames": self.frames}
        tmp = self.folder / (INDEX_FILE + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1))
        tmp.replace(self.folder / INDEX_FILE)

    def close(self) -> None:
        """Write the index."""
        self._write_index()


class Recording:
    """A recording folder opened for reading (validated index; frames load lazily)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        path = self.folder / INDEX_FILE
        if not path.is_file():
            raise ConfigError(f"{self.folder} is not a frame recording (no {INDEX_FILE}); record one with "
                              f"`cell record-frames --plugins DRIVER --frames N --out DIR`")
        try:
            doc = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path} is not valid JSON: {exc}") from None
        if doc.get("format") != FORMAT:
            raise ConfigError(f"{path}: unknown format {doc.get('format')!r} (expected {FORMAT})")
        try:
            k = doc["intrinsics"]
            self.intrinsics = CameraIntrinsics(float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"]),
                                               int(k["width"]), int(k["height"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{path}: bad intrinsics ({exc})") from None
        self.depth_unit = float(doc.get("depth_unit", 1e-3))
        self.source = str(doc.get("source", ""))
        self.entries: list[dict[str, Any]] = list(doc.get("frames", []))
        if not self.entries:
            raise ConfigError(f"{path}: the recording has no frames")

    def __len__(self) -> int:
        return len(self.entries)

    def frame(self, i: int) -> RecordedFrame:
        """Load frame ``i`` (raises :class:`ConfigError` for a missing or unreadable file)."""
        e = self.entries[i]
        rgb_path = self.folder / e["rgb"]
        bgr = cv2.imread(str(rgb_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ConfigError(f"cannot read {rgb_path}")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        k = self.intrinsics
        if rgb.shape[:2] != (k.height, k.width):
            raise ConfigError(f"{rgb_path} is {rgb.shape[1]}x{rgb.shape[0]}, the intrinsics say {k.width}x{k.height}")
        depth = None
        if e.get("depth"):
            raw = cv2.imread(str(self.folder / e["depth"]), cv2.IMREAD_UNCHANGED)
            if raw is None or raw.dtype != np.uint16:
                raise ConfigError(f"cannot read 16-bit depth {self.folder / e['depth']}")
            depth = (raw.astype(np.float64) * self.depth_unit).astype(np.float32)
        T = None if e.get("T_world_cam") is None else np.array(e["T_world_cam"], dtype=np.float64).reshape(4, 4)
        q = None if e.get("q") is None else np.array(e["q"], dtype=np.float64)
        return RecordedFrame(int(e.get("index", i)), rgb, depth, float(e.get("timestamp", 0.0)), T, q)

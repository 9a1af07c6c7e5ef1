"""Videos that play where people look: H.264 in MP4 (yuv420p, the moov atom first), which
browsers, GitHub and model-card pages play, written with PyAV (FFmpeg's libx264).

OpenCV's own writer gives MPEG-4 Part 2 (``mp4v``), which none of them plays.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cell.core.errors import UsageError


class H264Writer:
    """Frames (H×W×3 uint8, RGB or BGR as ``bgr`` says) into an H.264 MP4 at ``fps``.

    The size is fixed by the first frame; odd widths or heights are padded by one black pixel
    (yuv420p needs even ones), and a frame of another size is refused with :class:`UsageError`.
    ``crf``: libx264's constant quality (lower is better; 23 is its default)."""

    def __init__(self, path: str | Path, fps: float = 10.0, *, bgr: bool = False, crf: int = 23) -> None:
        import av

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps, self.bgr, self.crf = float(fps), bool(bgr), int(crf)
        self._av = av
        self._container: Any = av.open(str(self.path), "w", options={"movflags": "+faststart"})
        self._stream: Any = None
        self._shape: tuple[int, int] | None = None
        self.frames = 0

    def write(self, frame: np.ndarray) -> None:
        """Append one frame."""
        img = np.asarray(frame)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise UsageError(f"a video frame is H×W×3 uint8, got {img.shape} {img.dtype}")
        if self._shape is None:
            self._shape = (img.shape[0], img.shape[1])
            from fractions import Fraction
            self._stream = self._container.add_stream("libx264", rate=Fraction(self.fps).limit_denominator(1000))
            self._stream.height, self._stream.width = self._shape[0] + self._shape[0] % 2, self._shape[1] + self._shape[1] % 2
            self._stream.pix_fmt = "yuv420p"
            self._stream.options = {"crf": str(self.crf)}
        elif (img.shape[0], img.shape[1]) != self._shape:
            raise UsageError(f"frame {img.shape[1]}×{img.shape[0]} in a {self._shape[1]}×{self._shape[0]} video")
        if self._stream.height != img.shape[0] or self._stream.width != img.shape[1]:
            img = np.pad(img, ((0, self._stream.height - img.shape[0]), (0, self._stream.width - img.shape[1]), (0, 0)))
        vf = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="bgr24" if self.bgr else "rgb24")
        for packet in self._stream.encode(vf):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and close the file (idempotent)."""
        if self._container is None:
            return
        try:
            if self._stream is not None:
                for packet in self._stream.encode():
                    self._container.mux(packet)
        finally:
            self._container.close()
            self._container = None

    def __enter__(self) -> "H264Writer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

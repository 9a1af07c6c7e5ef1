"""The wrist video: an episode's frames encoded as H.264 (libx264, yuv420p, no B-frames, a key
frame every ``keyframe_interval`` frames), and episode videos joined into one MP4 file by
copying their packets, without decoding or encoding again.

Frame ``j`` of a file is presented at ``j / fps`` s; an episode whose first frame is frame
``j0`` of its file has ``from_timestamp = j0 / fps``. Without B-frames every packet is one
frame in presentation order, so a file can be cut after any frame and continued with another
episode's packets.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from cell.core.errors import ValidationError


def encode_frames(images: np.ndarray, path: str | Path, *, fps: int, crf: int = 23, keyframe_interval: int = 2) -> None:
    """Write ``images`` ((N, H, W, 3) uint8 RGB, N ≥ 1, H and W even) to ``path`` as an H.264
    MP4 at ``fps`` frames per second."""
    import av

    imgs = np.asarray(images)
    if imgs.ndim != 4 or imgs.shape[0] < 1 or imgs.shape[3] != 3 or imgs.dtype != np.uint8:
        raise ValidationError(f"images must be (N ≥ 1, H, W, 3) uint8, got {imgs.shape} {imgs.dtype}", field="images")
    if imgs.shape[1] % 2 or imgs.shape[2] % 2:
        raise ValidationError(f"H.264 in yuv420p needs even sizes, got {imgs.shape[2]}×{imgs.shape[1]}", field="images")
    tb = Fraction(1, int(fps))
    with av.open(str(path), "w", format="mp4", options={"movflags": "+faststart"}) as out:
        stream: Any = out.add_stream("libx264", rate=int(fps))
        stream.width, stream.height, stream.pix_fmt = imgs.shape[2], imgs.shape[1], "yuv420p"
        stream.codec_context.gop_size = int(keyframe_interval)
        stream.codec_context.max_b_frames = 0
        stream.options = {"crf": str(int(crf))}
        for k, img in enumerate(imgs):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            frame.pts, frame.time_base = k, tb
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)


def stream_signature(path: str | Path) -> tuple[str, int, int, bytes]:
    """(codec, width, height, codec extradata) of the video stream of ``path``: files with the
    same signature can be joined packet by packet."""
    import av

    with av.open(str(path)) as src:
        st = src.streams.video[0]
        return (st.codec_context.name, int(st.codec_context.width), int(st.codec_context.height),
                bytes(st.codec_context.extradata or b""))


def join_videos(parts: list[tuple[Path, int | None]], out_path: str | Path, *, fps: int) -> int:
    """Write ``out_path``: for each ``(file, keep)`` of ``parts`` in order, its first ``keep``
    frames (all when None), presented one after another at ``fps``. Returns the frames written.
    The parts must share one :func:`stream_signature`; the output takes the first one's."""
    import av

    tb = Fraction(1, int(fps))
    written = 0
    with av.open(str(out_path), "w", format="mp4", options={"movflags": "+faststart"}) as out:
        ost: Any = None
        for path, keep in parts:
            with av.open(str(path)) as src:
                ist = src.streams.video[0]
                if ost is None:
                    ost = out.add_stream_from_template(ist)
                    ost.time_base = tb
                taken = 0
                for packet in src.demux(ist):
                    if packet.dts is None or packet.pts is None:  # the demuxer's end-of-stream packet
                        continue
                    if keep is not None and taken >= keep:
                        break
                    packet.stream = ost
                    packet.time_base = tb
                    packet.pts = packet.dts = written
                    packet.duration = 1
                    out.mux(packet)
                    taken += 1
                    written += 1
                if keep is not None and taken < keep:
                    raise ValidationError(f"{path} has {taken} frames, {keep} were to be kept", field="video")
    return written


def count_frames(path: str | Path) -> int:
    """Video packets (= frames: no B-frames, one frame per packet) in ``path``."""
    import av

    with av.open(str(path)) as src:
        st = src.streams.video[0]
        return sum(1 for p in src.demux(st) if p.dts is not None and p.pts is not None)

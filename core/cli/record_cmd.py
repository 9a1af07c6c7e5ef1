"""``cell record-frames``: save camera frames of any driver as a replayable recording."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from cell.core.cli.common import plugin_options
from cell.core.cli.driver_open import open_driver
from cell.core.cli.output import emit_json, say
from cell.core.devices import CameraNotCalibrated
from cell.core.errors import UsageError
from cell.core.recording import FrameWriter


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``record-frames``."""
    p = sub.add_parser("record-frames", parents=[plugin_options()], formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                       help="save camera frames (RGB, depth, intrinsics, poses) for replay",
                       description="Capture --frames frames from the driver's camera and write DIR/recording.json "
                                   "with PNG colour and 16-bit depth; the replay camera reads it back. The arm does "
                                   "not move.")
    p.add_argument("--frames", type=int, required=True, help="number of frames")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--interval", type=float, default=0.0, help="seconds between frames")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_record)


def cmd_record(args: argparse.Namespace) -> int:
    """Record the frames; exit 0 when all were written."""
    if args.frames < 1:
        raise UsageError("--frames must be at least 1")
    od = open_driver(args)
    od.setup()
    writer = None
    try:
        for i in range(args.frames):
            q = od.driver.joint_state().q
            try:
                obs = od.driver.capture()
                rgb, depth, intr, ts, T = obs.rgb, obs.depth, obs.camera.intrinsics, obs.timestamp, obs.camera.T_world_cam
            except CameraNotCalibrated:  # a real camera without hand-eye: frames without poses
                frame = od.driver.capture_image()  # type: ignore[attr-defined]
                rgb, depth, intr, ts, T = frame.rgb, frame.depth, frame.intrinsics, frame.timestamp, None
            if writer is None:
                writer = FrameWriter(args.out, intr, source=od.plugin)
            writer.add(rgb, depth, ts, T_world_cam=T, q=q)
            if args.interval and i + 1 < args.frames:
                time.sleep(args.interval)
    finally:
        od.driver.close()
        if writer is not None:
            writer.close()
    n = len(writer.frames) if writer else 0
    if args.json:
        emit_json({"frames": n, "out": str(args.out), "driver": od.plugin})
    else:
        say(f"wrote {n} frames from '{od.plugin}' to {args.out}")
    return 0

"""``cell calibrate hand-eye``: eye-in-hand calibration with a ChArUco board through any driver."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cell.core.calibration.charuco import CharucoBoardSpec
from cell.core.calibration.config_write import write_hand_eye
from cell.core.calibration.procedure import CalibrationOptions, calibrate_hand_eye
from cell.core.calibration.views import ViewOptions
from cell.core.cli.common import plugin_options
from cell.core.cli.driver_open import open_driver
from cell.core.cli.output import emit_json, emit_table, say
from cell.core.errors import UsageError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``calibrate hand-eye``."""
    p = sub.add_parser("calibrate", help="calibrate the cell (hand-eye)")
    csub = p.add_subparsers(dest="calibration", required=True)
    h = csub.add_parser("hand-eye", parents=[plugin_options()], formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                        help="eye-in-hand calibration (T_flange_cam) with a ChArUco board",
                        description="Move the arm through views of a ChArUco board (it must be in view at the start "
                                    "pose), solve AX = XB with every OpenCV method, keep the best by residual and "
                                    "write hand_eye into the driver's config section. Simulated drivers place the "
                                    "board themselves and report the error against the simulator's truth.")
    h.add_argument("--json", action="store_true", help="print one JSON object")
    h.add_argument("--views", type=int, default=14, help="number of planned views")
    h.add_argument("--distance", type=float, default=0.30, help="camera-to-board distance (m)")
    h.add_argument("--velocity-scale", type=float, default=0.2, help="fraction of the joint velocity/acceleration limits")
    h.add_argument("--settle", type=float, default=0.5, help="wait before each capture on a real robot (s)")
    h.add_argument("--squares", default="7x5", help="board squares XxY")
    h.add_argument("--square-mm", type=float, default=40.0, help="square side (mm, as printed: measure it)")
    h.add_argument("--marker-mm", type=float, default=30.0, help="marker side (mm)")
    h.add_argument("--dictionary", default="DICT_5X5_100", help="aruco dictionary")
    h.add_argument("--out", type=Path, metavar="DIR", help="save every view's image here")
    h.add_argument("--dry-run", action="store_true", help="do not write the config file")
    h.add_argument("--write", type=Path, metavar="FILE", help="config file to write (default: the one read, else ./cell.toml)")
    h.set_defaults(func=cmd_hand_eye)


def _board(args: argparse.Namespace) -> CharucoBoardSpec:
    try:
        sx, sy = (int(v) for v in args.squares.lower().split("x"))
    except ValueError:
        raise UsageError(f"--squares must look like 7x5, got {args.squares!r}") from None
    spec = CharucoBoardSpec(sx, sy, args.square_mm / 1000.0, args.marker_mm / 1000.0, args.dictionary)
    spec.validate()
    return spec


def cmd_hand_eye(args: argparse.Namespace) -> int:
    """Run the calibration and report it; exit 0 when calibrated."""
    spec = _board(args)
    if args.views < 4:
        raise UsageError("--views must be at least 4")
    od = open_driver(args)
    opts = CalibrationOptions(board=spec, views=ViewOptions(n_views=args.views, distance=args.distance),
                              velocity_scale=args.velocity_scale, acceleration_scale=args.velocity_scale,
                              settle=args.settle, out_dir=args.out, min_views=min(8, args.views - 2))
    od.setup()
    try:
        oracle = od.oracle()
        if oracle is not None:
            oracle.place_calibration_board(spec)
        rep = calibrate_hand_eye(od.driver, opts)
        truth = oracle.true_T_flange_cam() if oracle is not None else None
        if truth is not None:
            rep.set_truth(truth)
    finally:
        od.driver.close()
    written = None
    target = args.write or od.config_file or Path("cell.toml")
    if not args.dry_run:
        note = f"method {rep.method}, residual {rep.residual_mm:.2f} mm / {rep.residual_deg:.3f} deg, {rep.n_views} views"
        written = str(write_hand_eye(target, od.plugin, rep.T_flange_cam, note=note))
    if args.json:
        emit_json({**rep.to_json(), "driver": od.plugin, "config_file": written, "section": od.plugin})
        return 0
    say(f"hand-eye calibration of '{od.plugin}': {rep.n_views} of {rep.n_planned} views used, {rep.seconds:.1f} s")
    rows = []
    for m in rep.methods:
        rows.append([m["method"] + (" *" if m["method"] == rep.method else ""),
                     "-" if m["residual_mm"] is None else f"{m['residual_mm']:.3f}",
                     "-" if m["residual_deg"] is None else f"{m['residual_deg']:.3f}",
                     f"{m['translation_error_mm']:.3f}" if m.get("translation_error_mm") is not None else "-",
                     f"{m['rotation_error_deg']:.3f}" if m.get("rotation_error_deg") is not None else "-",
                     m["error"] or ""])
    emit_table(rows, ["method", "residual mm", "residual deg", "error mm", "error deg", "failure"])
    T = rep.T_flange_cam
    say(f"T_flange_cam: t = {np.round(T[:3, 3] * 1000, 2).tolist()} mm")
    if rep.translation_error_mm is not None:
        say(f"against the simulator's truth: {rep.translation_error_mm:.2f} mm, {rep.rotation_error_deg:.3f} deg")
    say(f"wrote hand_eye to [{od.plugin}] in {written}" if written else "not written (--dry-run)")
    return 0

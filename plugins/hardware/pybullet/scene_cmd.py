"""``cell scene``: render one seeded simulated scene with its instruction and ground truth."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import cv2
import numpy as np

from cell.core.cli.output import say
from cell.core.errors import UsageError
from cell.core.geometry import invert
from cell.core.language.templates import SPLITS


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``scene``."""
    p = sub.add_parser("scene", help="render a seeded simulated scene (rgb, overlay, scene.json)",
                       description="Build the simulated scene for --seed, render the eye-in-hand view and write "
                                   "DIR/rgb.png, DIR/overlay.png and DIR/scene.json (blocks, poses, task, K).")
    p.add_argument("--seed", type=int, required=True, help="scene seed")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--target-type", default=None, help="force the type of the block to pick")
    p.add_argument("--split", default="train", choices=list(SPLITS),
                   help="instruction split: train (default), held_out or novel")
    p.add_argument("--gui", action="store_true", help="also open the simulator window (needs a display)")
    p.set_defaults(func=cmd_scene)


def scene_record(world) -> dict:  # type: ignore[no-untyped-def]
    """The scene.json content of a :class:`PyBulletWorld` after ``reset`` and ``render``."""
    st = world.sim_task
    spec = world.scene.spec
    T_world_cam = world.last_render_pose
    blocks = [{"id": b.id, "type": b.type, "color": b.color,
               "T_world_block": world.scene.T_world_block(world.client, b.id).tolist()} for b in spec.blocks]
    return {
        "seed": spec.seed,
        "instruction": st.task.instruction,
        "target_span": list(st.task.target_span),
        "base_span": list(st.task.base_span),
        "action": st.task.action,
        "template_id": st.task.template_id,
        "target_id": st.task.target_id,
        "base_id": st.task.base_id,
        "face": st.face,
        "blocks": blocks,
        "T_world_cam": T_world_cam.tolist(),
        "T_world_plane": np.asarray(spec.T_world_plane).tolist(),
        "K": world.intrinsics.K.tolist(),
        "image_size": [world.intrinsics.width, world.intrinsics.height],
        "T_cam_assembly": (invert(T_world_cam) @ world.T_world_assembly_now()).tolist(),
    }


def cmd_scene(args: argparse.Namespace) -> int:
    """Render the scene of ``--seed`` into ``--out``."""
    from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480
    from cell.plugins.hardware.pybullet.overlay import draw_scene_overlay
    from cell.plugins.hardware.pybullet.world import PyBulletWorld

    if args.gui and not os.environ.get("DISPLAY"):
        raise UsageError("--gui needs a display (DISPLAY is not set)")
    world = PyBulletWorld(intrinsics=D435I_COLOR_640x480, gui=args.gui)
    try:
        world.reset(args.seed, target_type=args.target_type, split=args.split)
        rgbd = world.render()
        rec = scene_record(world)
        if world.scene is None:  # reset() builds a scene or raises
            raise RuntimeError(f"seed {args.seed}: the world was reset without a scene")
        args.out.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(args.out / "rgb.png"), cv2.cvtColor(rgbd.rgb, cv2.COLOR_RGB2BGR))
        ov = draw_scene_overlay(rgbd.rgb, rgbd.segmentation, rec["blocks"], world.scene.bodies, rec["instruction"],
                                rec["target_id"], rec["base_id"])
        cv2.imwrite(str(args.out / "overlay.png"), cv2.cvtColor(ov, cv2.COLOR_RGB2BGR))
        (args.out / "scene.json").write_text(json.dumps(rec, indent=2))
    finally:
        world.close()
    say(f"{rec['instruction']}")
    say(f"wrote {args.out / 'rgb.png'}, {args.out / 'overlay.png'}, {args.out / 'scene.json'}")
    return 0

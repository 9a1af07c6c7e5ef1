"""Render the scene sheets of the blind instruction set: one picture per episode scene with a
number on each block, and a block list, for a writer who never sees the code.

The scenes are those of ``cell eval episodes --seed FIRST --episodes N`` (episode i has target
type ``BLOCK_TYPES[i mod 7]``), seen from the first survey view, so every written instruction
can be run as an episode on its own scene. The sheets are not kept in the repository (they are
made again from the seeds); the instructions written from them are (``instructions.jsonl``).

    python benchmarks/blind_set/render_sheets.py --first 1000 --n 500 --out runs/blind_sheets
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

SHAPES = {
    "cube": "a cube, about 4 cm on each side",
    "bar": "a long flat box, 8 × 4 × 2 cm",
    "cylinder": "a round cylinder standing upright, 4 cm across and 4 cm tall",
    "hole_block": "a 6 × 6 × 4 cm box with a round hole in its top",
    "peg": "a small round pin standing upright, 2 cm across and 5 cm tall",
    "slot_block": "a 6 × 4 cm box with a straight groove across its top",
    "tongue": "a thin flat plate standing on its edge, 1 cm thick, 4 cm wide and 5 cm tall",
}
ACTIONS = {
    "stack": "put the target on top of the base",
    "insert": "put the target (a pin) into the base's round hole",
    "combine": "put the target (the thin plate) into the base's groove",
    "front": "put the target beside the base on the base's side towards the TOP of the picture "
             "(towards the robot and the camera)",
    "back": "put the target beside the base on the base's side towards the BOTTOM of the picture",
    "left": "put the target beside the base on the base's LEFT side as seen in the picture",
    "right": "put the target beside the base on the base's RIGHT side as seen in the picture",
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first", type=int, default=1000)
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    from cell.core.blocks.vocabulary import BLOCK_TYPES
    from cell.core.logs import configure_logging
    from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480 as K
    from cell.plugins.hardware.pybullet.world import PyBulletWorld

    configure_logging(level="warning")
    args.out.mkdir(parents=True, exist_ok=True)
    w = PyBulletWorld(intrinsics=K)
    try:
        for i in range(args.n):
            seed = args.first + i
            st = w.reset(seed, target_type=BLOCK_TYPES[i % len(BLOCK_TYPES)])
            rgbd = w.render()
            img = cv2.resize(cv2.cvtColor(rgbd.rgb, cv2.COLOR_RGB2BGR), None, fx=1.5, fy=1.5,
                             interpolation=cv2.INTER_CUBIC)
            blocks = []
            for b in w.scene.spec.blocks:
                ys, xs = np.nonzero(rgbd.segmentation == w.scene.bodies[b.id])
                visible = xs.size >= 30
                blocks.append({"id": b.id, "shape": SHAPES[b.type], "in_picture": bool(visible)})
                if visible:
                    x, y = int(1.5 * xs.mean()), int(1.5 * ys.max()) + 14
                    y = min(y, img.shape[0] - 4)
                    cv2.rectangle(img, (x - 9, y - 15), (x + 9, y + 4), (255, 255, 255), -1)
                    cv2.putText(img, str(b.id), (x - 6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 2)
            cv2.imwrite(str(args.out / f"scene_{seed}.png"), img)
            t = st.task
            sheet = {"scene": seed, "blocks": blocks, "target": t.target_id, "base": t.base_id,
                     "action": t.action, "action_means": ACTIONS[t.action]}
            (args.out / f"scene_{seed}.json").write_text(json.dumps(sheet, indent=1))
    finally:
        w.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Where does the answer sit in the first survey view? Over seeded episode scenes: the image
offset of the target–base midpoint from the image centre, how often target and base are both
in the first view, and how often a later survey view is the first to show both.

The camera of an episode starts at the first survey view, which is chosen without the task;
this measures (with the simulator's ground truth, for the benchmark only) how far from the
middle of the image the answer lies. The episodes' own count of survey moves, with a
real grounder, is in ``cell eval episodes`` results (``survey_view``).

    python benchmarks/bench_survey.py [--scenes 100] [--seed 0] [--out results/survey.json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

MIN_PX = 250


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0, help="first scene seed")
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    from cell.core.geometry import invert
    from cell.core.logs import configure_logging
    from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480 as K
    from cell.plugins.hardware.pybullet.world import PyBulletWorld

    configure_logging(level="warning")
    w = PyBulletWorld(intrinsics=K)
    offsets, first_view, both_in_first, nearest_two = [], [], 0, 0
    with_three = 0
    for s in range(args.seed, args.seed + args.scenes):
        st = w.reset(s)
        spec = w.scene.spec
        T_cam_world = invert(w.robot.camera_pose())
        mid = 0.5 * (w.scene.T_world_block(w.client, spec.target_id)[:3, 3]
                     + w.scene.T_world_block(w.client, spec.base_id)[:3, 3])
        pc = T_cam_world[:3, :3] @ mid + T_cam_world[:3, 3]
        uv = np.array([K.fx * pc[0] / pc[2] + K.cx, K.fy * pc[1] / pc[2] + K.cy])
        offsets.append(float(np.linalg.norm(uv - [K.cx, K.cy])))
        # the blocks nearest the image centre: are they the answer (a camera aimed at the task)?
        centres = {}
        for b in spec.blocks:
            p = T_cam_world @ w.scene.T_world_block(w.client, b.id)[:, 3]
            centres[b.id] = np.hypot(K.fx * p[0] / p[2], K.fy * p[1] / p[2])
        if len(spec.blocks) >= 3:
            with_three += 1
            nearest_two += int(set(sorted(centres, key=centres.get)[:2]) == {spec.target_id, spec.base_id})
        found = None
        for i, q in enumerate(w.survey_q):
            w.robot.reset_joints(q)
            rgbd = w.render()
            seg = rgbd.segmentation
            vis = [int(np.count_nonzero(seg == w.scene.bodies[b])) for b in (spec.target_id, spec.base_id)]
            if min(vis) >= MIN_PX:
                found = i
                break
        first_view.append(-1 if found is None else found)
        both_in_first += int(found == 0)
        del st
    fv = np.array(first_view)
    out = {
        "scenes": args.scenes,
        "first_seed": args.seed,
        "survey_views": len(w.survey_q),
        "midpoint_offset_px_median": float(np.median(offsets)),
        "midpoint_offset_px_p10_p90": [float(np.percentile(offsets, 10)), float(np.percentile(offsets, 90))],
        "both_in_first_view": both_in_first / args.scenes,
        "first_view_showing_both": {str(k): int(np.sum(fv == k)) for k in sorted(set(fv.tolist()))},
        "needs_a_later_view": float(np.mean(fv != 0)),
        "in_no_view": float(np.mean(fv == -1)),
        "answer_is_the_two_blocks_nearest_the_centre": nearest_two / max(with_three, 1),
        "scenes_with_three_or_more_blocks": with_three,
        "min_visible_px": MIN_PX,
    }
    w.close()
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

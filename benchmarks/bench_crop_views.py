"""Does the grounder find the blocks wherever they are in the image, or only where the simulated
camera puts the answer (the image centre)? P@1 on 480×360 crops of the same images, centred and
in the four corners, through ``ground`` (a refusal is a miss), side by side.

Only images whose target and base boxes lie inside *every* crop are used, so each crop shows
both referents and the five variants differ only in where they appear. A grounder that reads
the scene scores the same in all five; one that learned where the answer usually is does not.

    python benchmarks/bench_crop_views.py --data data/val [--limit 1000] [--no-depth] [--plugins mdetr]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

CROP = (480, 360)


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--data", required=True)
    ap.add_argument("--limit", type=int, default=0)
    ap.add_argument("--no-depth", action="store_true")
    ap.add_argument("--plugins", default="mdetr")
    args = ap.parse_args()
    from cell.core.data import Camera, CameraIntrinsics, Observation
    from cell.core.datasets.examples import load_examples
    from cell.core.evaluation.grounding import example_observation, ground_outcome, role_hits
    from cell.core.logs import configure_logging
    from cell.core.session import open_session
    from cell.core.stages import StageContext

    configure_logging(level="warning")
    session = open_session(plugins=args.plugins, needed=["grounding"])
    entry = session.entries["grounding"]
    g = entry.create(session.stage_configs.get("grounding"))
    g.setup(StageContext(plugin=entry.plugin))
    cw, ch = CROP
    exs = load_examples(args.data, limit=args.limit)
    hits = {v: {"target": 0, "base": 0, "refused": 0} for v in ("centre", "top_left", "top_right", "bottom_left",
                                                                  "bottom_right")}
    used = 0
    t0 = time.perf_counter()
    for ex in exs:
        W, H = ex.width, ex.height
        offsets = {"centre": ((W - cw) // 2, (H - ch) // 2), "top_left": (0, 0), "top_right": (W - cw, 0),
                   "bottom_left": (0, H - ch), "bottom_right": (W - cw, H - ch)}
        boxes = {r: np.asarray(ex.boxes[r], float) for r in ("target", "base")}
        if not all(b[0] >= ox and b[1] >= oy and b[2] <= ox + cw and b[3] <= oy + ch
                   for b in boxes.values() for ox, oy in offsets.values()):
            continue
        used += 1
        full = example_observation(ex, use_depth=not args.no_depth)
        K = full.camera.intrinsics.K
        for v, (ox, oy) in offsets.items():
            Kc = K.copy()
            Kc[0, 2] -= ox
            Kc[1, 2] -= oy
            depth = None if full.depth is None else np.ascontiguousarray(full.depth[oy:oy + ch, ox:ox + cw])
            obs = Observation(rgb=np.ascontiguousarray(full.rgb[oy:oy + ch, ox:ox + cw]),
                              camera=Camera(CameraIntrinsics.from_K(Kc, cw, ch), np.eye(4)), depth=depth)
            res = ground_outcome(g, obs, ex.caption)
            hits[v]["refused"] += int(res.refused)
            for r, hit in role_hits(res.result, boxes, offset_xy=(ox, oy)).items():
                hits[v][r] += int(hit)
    g.close()
    out = {"data": args.data, "depth": not args.no_depth, "images_used": used, "images": len(exs),
           "crop": list(CROP), "seconds": round(time.perf_counter() - t0, 1)}
    for v, h in hits.items():
        out[v] = {"p_at_1_target": h["target"] / max(used, 1), "p_at_1_base": h["base"] / max(used, 1),
                  "refused": h["refused"]}
    corners = [out[v] for v in ("top_left", "top_right", "bottom_left", "bottom_right")]
    out["corner_mean"] = {k: float(np.mean([c[k] for c in corners])) for k in ("p_at_1_target", "p_at_1_base")}
    sys.stdout.write(json.dumps(out) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

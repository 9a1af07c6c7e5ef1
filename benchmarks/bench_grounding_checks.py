"""The mdetr grounder's depth checks switched on one after another, side by side on the same images
(RGB-D): Table I (COCO AP / AP50 via pycocotools, as ``cell eval grounding``) and the role boxes
missed (IoU < 0.5 of 2 × images) per variant.

    python benchmarks/bench_grounding_checks.py --data data2/dev [--images 1000] [--threads 1] [--json]

Variants (each adds one switch to the one before it; the last is the shipped default):

- ``base``: colours read on whole boxes, any anchor that may fit, sizes only;
- ``+color_on_block``: colours read on the candidate block's own depth pixels;
- ``+decided_anchors``: a relation anchor that fits its type outranks undecidable ones;
- ``+openings``: hole block / slot block / cube told apart by the opening in the top;
- ``+blocks_only``: a box in which depth shows no block satisfies no role;
- ``+relation_on_measured``: a referent's relation is read only on pixels measuring as one block;
- ``+unique_anchors``: of several possible anchors, those under which one referent lies on the side;
- ``+join_occluded``: a block part beyond an occluder joins the block;
- ``+maximal_mentions``: the target and base phrases are the instruction's two arguments.

The confidence that ranks the boxes is the shipped one (``RoleDecision.confidence``) for every variant.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

STEPS = ("color_on_block", "decided_anchors", "verify_openings", "blocks_only", "relation_on_measured",
         "unique_anchors", "join_occluded", "maximal_mentions")
"""The grounder switches in the order they were added; ``base`` has them all off."""
NAMES = {"verify_openings": "openings"}


def _variants() -> dict[str, dict[str, bool]]:
    """Each variant switches on one more of :data:`STEPS` than the one before."""
    out = {"base": dict.fromkeys(STEPS, False)}
    for i, step in enumerate(STEPS):
        out["+" + NAMES.get(step, step)] = {s: j <= i for j, s in enumerate(STEPS)}
    return out


VARIANTS: dict[str, dict[str, bool]] = _variants()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--images", type=int, default=0, help="first N images (0 = all)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    from tqdm import tqdm

    from cell.core.data.grounding import box_iou
    from cell.core.logs import configure_logging
    from cell.plugins.grounding.mdetr.config import MdetrConfig
    from cell.plugins.grounding.mdetr.data import load_examples, read_depth_of, read_resized
    from cell.plugins.grounding.mdetr.eval import table_one
    from cell.plugins.grounding.mdetr.grounder import MdetrGrounder

    configure_logging(level="warning")
    g = MdetrGrounder(MdetrConfig(num_threads=args.threads))
    g.setup()
    base = g.config
    exs = load_examples(args.data, limit=args.images)
    preds: dict[str, list] = {v: [] for v in VARIANTS}
    misses = dict.fromkeys(VARIANTS, 0)
    for ex in tqdm(exs, desc="images"):
        rgb = read_resized(ex.path, (ex.width, ex.height))
        depth, K = read_depth_of(ex)
        scale = np.array([ex.width, ex.height] * 2, float)
        for name, switches in VARIANTS.items():
            g.config = dataclasses.replace(base, **switches)
            dec, _ = g.infer(rgb, ex.caption, depth, K)
            p = {r: (dec[r].best.box_xyxy * scale, dec[r].confidence()) for r in ("target", "base")}
            misses[name] += sum(box_iou(p[r][0], ex.boxes[r]) < 0.5 for r in p)
            preds[name].append(p)
    g.config = base
    out = {}
    for name in VARIANTS:
        m = table_one([e.boxes for e in exs], preds[name], [(e.width, e.height) for e in exs])
        out[name] = {"AP": round(m["AP"], 4), "AP50": round(m["AP50"], 4), "AP75": round(m["AP75"], 4),
                     "p_at_1_target": round(m["p_at_1_target"], 4), "p_at_1_base": round(m["p_at_1_base"], 4),
                     "role_misses": int(misses[name]), "images": len(exs)}
    if args.json:
        print(json.dumps({"data": args.data, "variants": out}))
        return
    print(f"{'variant':<22} {'AP':>7} {'AP50':>7} {'AP75':>7} {'P@1 t':>7} {'P@1 b':>7} {'misses':>7}   ({args.data}, "
          f"{len(exs)} images, {2 * len(exs)} role boxes)")
    for name, m in out.items():
        print(f"{name:<22} {m['AP']:7.4f} {m['AP50']:7.4f} {m['AP75']:7.4f} {m['p_at_1_target']:7.4f} "
              f"{m['p_at_1_base']:7.4f} {m['role_misses']:7d}")


if __name__ == "__main__":
    main()

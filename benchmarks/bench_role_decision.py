"""MDETR role decision variants side by side on the same network outputs (one forward pass per
image and caption): MDETR's ranking alone, the joint colour-verified decision with role scores,
and with mention scores (the shipped default), at several ambiguity ratios.

    python benchmarks/bench_role_decision.py --data data2/val --images 300 [--ratios 0.6,0.75,0.9]

Per variant and ratio, percentages of images: ``ok`` both roles right (IoU ≥ 0.5) and accepted
by the grounder's rule, ``refused``, ``wrong`` (accepted but a role is wrong), ``both_right``
(before refusals), ``absent_refused`` (the image's absent-referent caption refused).
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--images", type=int, default=300)
    ap.add_argument("--ratios", default="0.6,0.75,0.9")
    args = ap.parse_args()
    from tqdm import tqdm

    from cell.core.data.grounding import box_iou
    from cell.plugins.grounding.mdetr.attributes import verify_colors
    from cell.plugins.grounding.mdetr.config import MdetrConfig
    from cell.plugins.grounding.mdetr.data import absent_variant, load_examples, read_resized
    from cell.plugins.grounding.mdetr.grounder import MdetrGrounder

    ratios = [float(r) for r in args.ratios.split(",")]
    base_cfg = MdetrConfig(verify_color=False)
    g = MdetrGrounder(base_cfg)
    g.setup()
    floor = g.config.color_min_score

    def iou(a, b) -> float:  # type: ignore[no-untyped-def]
        return box_iou(np.asarray(a), np.asarray(b))

    variants = {
        "mdetr_ranking": lambda d, rgb, cap: d,
        "joint_role_scores": lambda d, rgb, cap: verify_colors(d, rgb, cap, iou, min_score=floor, mention=False),
        "joint_mention_scores": lambda d, rgb, cap: verify_colors(d, rgb, cap, iou, min_score=floor, mention=True),
    }
    keys = ("ok", "refused", "wrong", "both_right", "absent_refused")
    stats = {(v, r): dict.fromkeys(keys, 0) for v in variants for r in ratios}
    exs = load_examples(args.data, limit=args.images)
    for ex in tqdm(exs, desc="images"):
        rgb = read_resized(ex.path, (ex.width, ex.height))
        scale = np.array([ex.width, ex.height] * 2, float)
        absent = absent_variant(ex)[1]
        raw, raw_abs = g.infer(rgb, ex.caption)[0], g.infer(rgb, absent)[0]
        for v, fn in variants.items():
            d, da = fn(raw, rgb, ex.caption), fn(raw_abs, rgb, absent)
            right = all(iou(d[r].best.box_xyxy * scale, ex.boxes[r]) >= 0.5 for r in ("target", "base"))
            for ratio in ratios:
                g.config = dataclasses.replace(base_cfg, ambiguity_ratio=ratio)
                st = stats[(v, ratio)]
                st["both_right"] += right
                refused = any(g.refuses(d[r]) for r in ("target", "base"))
                st["refused" if refused else ("ok" if right else "wrong")] += 1
                st["absent_refused"] += any(g.refuses(da[r]) for r in ("target", "base"))
    n = max(len(exs), 1)
    out = {f"{v}@{r}": {k: round(100.0 * x / n, 1) for k, x in st.items()} for (v, r), st in stats.items()}
    print(json.dumps({"data": args.data, "images": len(exs), "variants": out}, indent=1))


if __name__ == "__main__":
    main()

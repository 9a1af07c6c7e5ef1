"""How the mdetr grounder reads phrasings it was not trained on: the role tagger's per-token
argmax, the tagger decoded over the instruction's mentions, the decoding with the action
phrasing's cue, and with the two phrases the instruction's arguments (the shipped
default, ``maximal_mentions``), side by side on the same images, per sentence template.

    python benchmarks/bench_phrasings.py --data data2/val_heldout data2/val_novel [--images 300]

For each data folder and variant: Table I (AP, AP50, P@1 per role; `cell eval grounding`'s
protocol, RGB-D) and, per template, the fraction of role boxes with IoU ≥ 0.5 and of role phrases
whose span is exactly the annotated one; ``action_accuracy``: the fraction of instructions whose
action, read outside the grounded phrases, is the one asked for. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import collections
import json
from pathlib import Path

import numpy as np

VARIANTS = {
    "tagger_argmax": {"decode_spans": False},
    "mentions": {"decode_spans": True, "cue_weight": 0.0, "maximal_mentions": False},
    "mentions+cue": {"maximal_mentions": False},
    "mentions+cue+arguments": {},
}


def run(data: str, images: int, threads: int) -> dict:
    from tqdm import tqdm

    from cell.core.data.grounding import box_iou
    from cell.plugins.grounding.mdetr.config import MdetrConfig
    from cell.plugins.grounding.mdetr.data import load_examples, read_depth_of, read_resized
    from cell.plugins.grounding.mdetr.eval import table_one
    from cell.plugins.grounding.mdetr.grounder import MdetrGrounder, parse_action

    records = json.loads(next(Path(data).glob("grounding_*.json")).read_text())["images"]
    meta = {im["id"]: im.get("template_id", "?") for im in records}
    actions = {im["id"]: im.get("action") for im in records}
    exs = load_examples(data, limit=images)
    out: dict = {}
    for name, kw in VARIANTS.items():
        g = MdetrGrounder(MdetrConfig(num_threads=threads, **kw))
        g.setup()
        preds, per = [], collections.defaultdict(lambda: np.zeros(3))
        action_ok = 0
        for ex in tqdm(exs, desc=f"{Path(data).name} {name}", unit="img"):
            rgb = read_resized(ex.path, (ex.width, ex.height))
            dk = read_depth_of(ex)
            depth, K = dk if dk is not None else (None, None)
            dec, _ = g.infer(rgb, ex.caption, depth, K)
            scale = np.array([ex.width, ex.height, ex.width, ex.height], float)
            preds.append({r: (dec[r].best.box_xyxy * scale, dec[r].confidence()) for r in ("target", "base")})
            t = meta.get(ex.image_id, "?")
            action_ok += parse_action(ex.caption, [dec[r].span for r in ("target", "base") if dec[r].span]) \
                == actions.get(ex.image_id)
            for r in ("target", "base"):
                per[t] += (1, box_iou(dec[r].best.box_xyxy * scale, ex.boxes[r]) >= 0.5,
                           tuple(dec[r].span or ()) == tuple(ex.spans[r]))
        m = table_one([e.boxes for e in exs], preds, [(e.width, e.height) for e in exs])
        m = {k: round(float(v), 4) for k, v in m.items()}
        m["action_accuracy"] = round(action_ok / max(len(exs), 1), 4)
        m["templates"] = {t: {"hit": round(v[1] / v[0], 3), "span_exact": round(v[2] / v[0], 3)}
                          for t, v in sorted(per.items())}
        out[name] = m
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--images", type=int, default=0, help="first N images (0 = all)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    from cell.core.logs import configure_logging

    configure_logging(level="warning")
    print(json.dumps({d: run(d, args.images, args.threads) for d in args.data}, indent=1))


if __name__ == "__main__":
    main()

"""Where a grounder fails, image by image: every caption of a ``cell datagen`` folder through
``ground``, as a user meets the stage, with a picture of each failure.

    python benchmarks/bench_grounding_failures.py --data data/probe --out DIR [--plugins mdetr] [--limit N]
        [--set SECTION.KEY=VALUE]

Writes ``DIR/rows.jsonl`` (one line per image: the caption, the text the grounder read it as where it
exposes one, the outcome — right, wrong, or refused by kind — the refusal's message, per role whether the
box hit the true one at IoU ≥ 0.5, and the image's blocks: type, colour, visible fraction, box) and
``DIR/<image>.png`` for every image not answered right: the true target (green) and base (cyan) boxes,
the grounded ones (red), the caption. Prints one JSON object: the outcome counts and per-role P@1. Meant
for development splits (``docs/mdetr.md``), not the reported ones.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import numpy as np

TRUE_COLOURS = {"target": (0, 200, 0), "base": (0, 200, 200)}
"""RGB of the true boxes in the pictures."""
GROUNDED = (230, 0, 0)
"""RGB of the grounded boxes."""


def overlay(rgb: np.ndarray, caption: str, truth: dict[str, Any], grounded: dict[str, Any] | None) -> np.ndarray:
    """``rgb`` (H×W×3 uint8) with the true and grounded boxes (xyxy px) and the caption drawn on it."""
    img = np.ascontiguousarray(rgb.copy())
    for role, colour in TRUE_COLOURS.items():
        x1, y1, x2, y2 = (int(round(float(v))) for v in truth[role])
        cv2.rectangle(img, (x1, y1), (x2, y2), colour, 2)
        cv2.putText(img, role[0].upper(), (x1, max(y1 - 3, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1)
        if grounded is not None:
            g1, h1, g2, h2 = (int(round(float(v))) for v in grounded[role])
            cv2.rectangle(img, (g1, h1), (g2, h2), GROUNDED, 1)
            cv2.putText(img, role[0], (g1, min(h2 + 12, img.shape[0] - 2)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, GROUNDED, 1)
    cv2.putText(img, caption[:95], (5, img.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1)
    return img


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True, help="folder for rows.jsonl and the failure pictures")
    ap.add_argument("--plugins", default="mdetr")
    ap.add_argument("--limit", type=int, default=0)
    ap.add_argument("--set", dest="sets", action="append", default=[], help="config overrides (KEY=VALUE)")
    args = ap.parse_args()

    from tqdm import tqdm

    from cell.core.blocks.vocabulary import BLOCK_TYPES
    from cell.core.datasets.examples import load_examples
    from cell.core.errors import CellError
    from cell.core.evaluation.grounding import example_observation, ground_outcome, role_hits
    from cell.core.session import open_session
    from cell.core.stages import StageContext

    sys.path.insert(0, str(Path(__file__).parent))
    from bench_refusals import block_annotations

    data, out = Path(args.data), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    session = open_session(plugins=args.plugins, sets=args.sets, needed=["grounding"])
    entry = session.entries["grounding"]
    stage = entry.create(session.stage_configs.get("grounding"))
    stage.setup(StageContext(plugin=entry.plugin))
    exs = load_examples(args.data, limit=args.limit)
    blocks = block_annotations(data)
    kinds: Counter = Counter()
    hits_n: Counter = Counter()
    with open(out / "rows.jsonl", "w") as rows:
        for ex in tqdm(exs, desc="failures", unit="img"):
            obs = example_observation(ex)
            o = ground_outcome(stage, obs, ex.caption)
            hits = role_hits(o.result, ex.boxes)
            kind = o.kind if o.result is None else ("right" if all(hits.values()) else "wrong")
            kinds[kind] += 1
            hits_n.update(r for r, h in hits.items() if h)
            read_as = None
            if hasattr(stage, "read"):  # a grounder that reads the instruction first says how it read it
                try:
                    read_as = stage.read(ex.caption)[1]
                except CellError as exc:
                    read_as = f"<{type(exc).__name__}>"
            rel = str(ex.path.relative_to(data)).replace("\\", "/")
            grounded = ({r: [float(v) for v in getattr(o.result, r).box_xyxy] for r in ("target", "base")}
                        if o.result is not None else None)
            row = {"image": rel, "caption": ex.caption, "read_as": read_as, "outcome": kind, "message": o.message,
                   "hits": hits, "grounded": grounded,
                   "blocks": [{"role": a.get("role"), "type": BLOCK_TYPES[a["category_id"] - 1], "color": a["color"],
                               "visib_fract": round(float(a["visib_fract"]), 3),
                               "bbox": [int(round(float(v))) for v in a["bbox"]]} for a in blocks.get(rel, [])]}
            rows.write(json.dumps(row) + "\n")
            if kind != "right":
                img = overlay(obs.rgb, ex.caption, ex.boxes, grounded)
                cv2.imwrite(str(out / (rel.replace("/", "_").rsplit(".", 1)[0] + ".png")),
                            cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    stage.close()
    n = max(len(exs), 1)
    print(json.dumps({"data": str(args.data), "plugin": entry.plugin, "images": len(exs), "outcomes": dict(kinds),
                      "all_right": kinds["right"] / n, "p_at_1_target": hits_n["target"] / n,
                      "p_at_1_base": hits_n["base"] / n}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

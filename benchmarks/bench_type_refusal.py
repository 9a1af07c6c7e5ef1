"""Does the mdetr grounder refuse a block type that is not in view, and what does the refusal
cost on true instructions? Side by side, with the type refusal (the product) and without it
(``type_in_view`` ignored):

* ``true``: each image's own instruction; a refusal is a miss (``refused`` per variant, and
  how many of them the type rule caused);
* ``absent_type``: the base phrase replaced by "the <its colour> <noun of a type no block in
  the image has>" (images whose base phrase names no colour are skipped); a refusal is right.

    python benchmarks/bench_type_refusal.py --data data/dev [--limit 500]

Uses the data's depth images (the type is measured from depth; without depth nothing changes).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def _scene_types(ex) -> set[str]:  # type: ignore[no-untyped-def]
    from cell.core.blocks.vocabulary import BLOCK_TYPES
    folder = Path(ex.path).parent.parent
    gt = json.loads((folder / "scene_gt.json").read_text())[str(int(Path(ex.path).stem))]
    return {BLOCK_TYPES[int(o["obj_id"]) - 1] for o in gt}


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--data", required=True)
    ap.add_argument("--limit", type=int, default=0)
    args = ap.parse_args()
    from dataclasses import replace

    from cell.core.blocks.vocabulary import BLOCK_TYPES, TYPE_NOUNS
    from cell.core.evaluation.grounding import example_observation, ground_outcome
    from cell.core.logs import configure_logging
    from cell.plugins.grounding.mdetr import grounder as G
    from cell.plugins.grounding.mdetr.attributes import phrase_color
    from cell.plugins.grounding.mdetr.config import MdetrConfig
    from cell.core.datasets.examples import load_examples

    configure_logging(level="warning")
    g = G.MdetrGrounder(MdetrConfig())
    g.setup()
    infer = g.infer

    def without_rule(*a, **kw):  # type: ignore[no-untyped-def]
        dec, off = infer(*a, **kw)
        return {r: replace(d, type_in_view=None) for r, d in dec.items()}, off

    exs = load_examples(args.data, limit=args.limit)
    rng = np.random.default_rng(0)
    counts = {v: {"true": 0, "true_refused": 0, "true_refused_by_type": 0, "absent": 0, "absent_refused": 0}
              for v in ("with_rule", "without_rule")}
    t0 = time.perf_counter()
    for ex in exs:
        obs = example_observation(ex)
        if obs.depth is None:
            continue
        s, e = ex.spans["base"]
        color = phrase_color(ex.caption[s:e])
        absent_types = [t for t in BLOCK_TYPES if t not in _scene_types(ex)]
        absent = None
        if color and absent_types:
            t = absent_types[int(rng.integers(len(absent_types)))]
            noun = TYPE_NOUNS[t][0]
            absent = ex.caption[:s] + f"the {color} {noun}" + ex.caption[e:]
        for variant in ("with_rule", "without_rule"):
            g.infer = infer if variant == "with_rule" else without_rule  # type: ignore[method-assign]
            c = counts[variant]
            c["true"] += 1
            own = ground_outcome(g, obs, ex.caption)
            c["true_refused"] += int(own.refused)
            c["true_refused_by_type"] += int(own.refused and "measures no candidate as" in own.message)
            if absent is not None:
                c["absent"] += 1
                c["absent_refused"] += int(ground_outcome(g, obs, absent).refused)
    out = {"data": args.data, "images": len(exs), "seconds": round(time.perf_counter() - t0, 1)}
    for v, c in counts.items():
        out[v] = {**c, "true_refused_rate": c["true_refused"] / max(c["true"], 1),
                  "absent_refused_rate": c["absent_refused"] / max(c["absent"], 1)}
    g.close()
    sys.stdout.write(json.dumps(out) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Why a grounder refuses, and whether it refuses what it should.

    python benchmarks/bench_refusals.py --data data/calib [--plugins mdetr] [--limit 300] [--out FILE] [--rows FILE]

On every image of a ``cell datagen`` folder, through ``ground`` as a user meets the stage:

- the image's own caption (its referents are unique by construction): right, wrong, or refused
  (by kind: ambiguous, nothing grounded, other) — every refusal here is a false one;
- its absent-referent caption (one phrase names a colour no visible block has): refused as
  ``NothingGrounded`` or not;
- where the image allows it, an *ambiguous* caption: one phrase replaced by "the <colour>
  block" or "the <noun>" where two or more well-visible blocks other than the other role's
  block share that colour or type (:func:`ambiguous_variant`); the right answer is a refusal.

Prints one JSON object: counts and rates per kind. ``--rows FILE`` also writes one JSON line per image
(its caption, the outcome of each caption, the refusal's message, the boxes grounded and the true ones), to
read where the false refusals and the wrong answers come from.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

MIN_VISIB = 0.6
"""Visible fraction a block needs to count as a second referent of an ambiguous phrase."""
MIN_AREA_PX = 600
"""Visible box area (px) a block needs to count as a second referent."""


def block_annotations(data_dir: Path) -> dict[str, list[dict[str, Any]]]:
    """Image file name (relative to ``data_dir``) → the per-block annotations of every shard."""
    out: dict[str, list[dict[str, Any]]] = {}
    for f in sorted(Path(data_dir).glob("*/*/scene_grounding.json")):
        d = json.loads(f.read_text())
        names = {im["id"]: im["file_name"] for im in d["images"]}
        for a in d["annotations"]:
            out.setdefault(names[a["image_id"]], []).append(a)
    return out


def _inside(a: dict[str, Any], W: int, H: int) -> bool:
    x, y, w, h = a.get("bbox_obj") or a["bbox"]
    return x >= 0 and y >= 0 and x + w <= W and y + h <= H


def ambiguous_variant(caption: str, spans: dict[str, tuple[int, int]], blocks: list[dict[str, Any]],
                      W: int, H: int, rng: np.random.Generator) -> tuple[str, str, str] | None:
    """(role, caption, kind) with one role's phrase replaced by a description two or more
    well-visible blocks (not the other role's) fit, or None where the image has no such pair.
    ``kind``: "colour" ("the red block") or "type" ("the cylinder")."""
    from cell.core.blocks.vocabulary import BLOCK_TYPES, COLOR_SYNONYMS, TYPE_NOUNS

    options = []
    for role in ("target", "base"):
        other = "base" if role == "target" else "target"
        other_id = next((b["block_id"] for b in blocks if b["role"] == other), None)
        pool = [b for b in blocks if b["block_id"] != other_id and b["visib_fract"] >= MIN_VISIB
                and b["area"] >= MIN_AREA_PX and _inside(b, W, H)]
        colours = Counter(b["color"] for b in pool)
        types = Counter(BLOCK_TYPES[b["category_id"] - 1] for b in pool)
        options += [(role, "colour", c) for c, n in colours.items() if n >= 2]
        options += [(role, "type", t) for t, n in types.items() if n >= 2]
    if not options:
        return None
    role, kind, value = options[int(rng.integers(len(options)))]
    phrase = (f"the {COLOR_SYNONYMS[value][0]} block" if kind == "colour" else f"the {TYPE_NOUNS[value][0]}")
    s, e = spans[role]
    if caption[s:s + 3] == "The":
        phrase = "T" + phrase[1:]
    return role, caption[:s] + phrase + caption[e:], kind


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--data", required=True)
    ap.add_argument("--plugins", default="mdetr")
    ap.add_argument("--limit", type=int, default=300)
    ap.add_argument("--set", dest="sets", action="append", default=[], help="config overrides (KEY=VALUE)")
    ap.add_argument("--out", default="")
    ap.add_argument("--rows", default="", help="write one JSON line per image to this file")
    args = ap.parse_args()

    from tqdm import tqdm

    from cell.core.datasets.examples import absent_variant, load_examples
    from cell.core.evaluation.grounding import example_observation, ground_outcome, role_hits
    from cell.core.session import open_session
    from cell.core.stages import StageContext

    session = open_session(plugins=args.plugins, sets=args.sets, needed=["grounding"])
    entry = session.entries["grounding"]
    stage = entry.create(session.stage_configs.get("grounding"))
    stage.setup(StageContext(plugin=entry.plugin))
    exs = load_examples(args.data, limit=args.limit)
    blocks = block_annotations(Path(args.data))

    true_c: Counter = Counter()
    absent_c: Counter = Counter()
    amb_c: Counter = Counter()
    amb_kind: Counter = Counter()
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for ex in tqdm(exs, desc="refusals", unit="img"):
        obs = example_observation(ex)
        own = ground_outcome(stage, obs, ex.caption)
        kind: str = own.kind
        if own.result is not None:
            kind = "right" if all(role_hits(own.result, ex.boxes).values()) else "wrong"
        true_c[kind] += 1
        absent_caption = absent_variant(ex)[1]
        absent = ground_outcome(stage, obs, absent_caption)
        absent_c[absent.kind] += 1
        rel = str(ex.path.relative_to(Path(args.data))).replace("\\", "/")
        row: dict[str, Any] = {
            "image": rel, "caption": ex.caption, "true": kind, "message": own.message,
            "true_boxes": {r: [float(v) for v in ex.boxes[r]] for r in ("target", "base")},
            "boxes": ({r: [float(v) for v in getattr(own.result, r).box_xyxy] for r in ("target", "base")}
                      if own.result is not None else None),
            "absent_caption": absent_caption, "absent": absent.kind}
        anns = blocks.get(rel, [])
        var = ambiguous_variant(ex.caption, ex.spans, anns, ex.width, ex.height,
                                np.random.default_rng([ex.image_id, 11]))
        if var is not None:
            k = ground_outcome(stage, obs, var[1]).kind
            amb_c[k] += 1
            amb_kind[(var[2], k != "grounded")] += 1
            row.update(ambiguous_caption=var[1], ambiguous=k)
        rows.append(row)
    stage.close()
    n = max(len(exs), 1)
    na = max(sum(amb_c.values()), 1)
    res = {
        "data": str(args.data), "plugin": entry.plugin, "images": len(exs),
        "true": dict(true_c), "true_right": true_c["right"] / n,
        "true_refused": (true_c["ambiguous"] + true_c["nothing"] + true_c["other"]) / n,
        "true_wrong": true_c["wrong"] / n,
        "absent": dict(absent_c), "absent_refused": absent_c["nothing"] / n,
        "ambiguous_captions": sum(amb_c.values()), "ambiguous": dict(amb_c),
        "ambiguous_refused": (na - amb_c["grounded"]) / na if amb_c else None,
        "ambiguous_refused_as_ambiguous": amb_c["ambiguous"] / na if amb_c else None,
        "ambiguous_refused_by_kind": {f"{k}": round(v, 4) for k, v in
                                      {kk: amb_kind[(kk, True)] / max(amb_kind[(kk, True)] + amb_kind[(kk, False)], 1)
                                       for kk in ("colour", "type")}.items()},
        "seconds_per_image": (time.perf_counter() - t0) / n,
    }
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1))
    if args.rows:
        Path(args.rows).write_text("".join(json.dumps(r) + "\n" for r in rows))
    sys.stdout.write(json.dumps(res) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

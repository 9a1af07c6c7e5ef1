"""Calibrate the "not in view" threshold of a weights file on validation images.

    python -m cell.plugins.grounding.mdetr.calibrate --weights FILE --data DIR [--images 300]

For the first N images, the score of the replaced role in each absent-referent caption
(:func:`~cell.core.datasets.examples.absent_variant`) and the lower role score of each
original caption are collected (the phrases decoded over the captions' mentions, as the grounder
reads them); the threshold is written into the weights' metadata as ``min_score`` (the grounder's default): by default the
threshold refusing the most absent referents while refusing at most 2 % of the true captions.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np


def collect_scores(model: Any, data: Any, indices: list[int], batch_size: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """(scores of absent roles, min role scores of present captions). The phrases are decoded
    over the captions' mentions as the grounder does
    (:func:`cell.plugins.grounding.mdetr.spans.decode_roles`)."""
    import torch

    from cell.plugins.grounding.mdetr.roles import predict_roles

    absent, present = [], []
    model.eval()
    with torch.no_grad():
        for s in range(0, len(indices), batch_size):
            chunk = indices[s:s + batch_size]
            for neg in (True, False):
                images, feats, mask, _ = data.batch(chunk, [neg] * len(chunk))
                out = model(model.normalize_images(images), feats, mask)
                for b, i in enumerate(chunk):
                    off = data.negatives[i][4] if neg else data.text[i][1]
                    text = data.negatives[i][1] if neg else data.examples[i].caption
                    dec = predict_roles(out, b, off, text=text)
                    if neg:
                        absent.append(dec[data.negatives[i][0]].best.score)
                    else:
                        present.append(min(dec["target"].best.score, dec["base"].best.score))
    return np.array(absent), np.array(present)


def best_threshold(absent: np.ndarray, present: np.ndarray, max_present_refused: float | None = 0.02
                   ) -> tuple[float, float, float]:
    """(threshold, absent refused, present refused): the threshold refusing the most
    absent-referent captions while refusing at most ``max_present_refused`` of the true ones
    (a refused true instruction is a failed episode); ``None`` → maximise their difference."""
    best = (0.0, 0.0, 0.0, -1.0)
    for t in np.linspace(0.0, 0.9, 91):
        a, p = float((absent < t).mean()), float((present < t).mean())
        if max_present_refused is None:
            score = a - p
        elif p <= max_present_refused:
            score = a - 1e-6 * t
        else:
            continue
        if score > best[3]:
            best = (float(t), a, p, score)
    return best[0], best[1], best[2]


def main() -> int:
    ap = argparse.ArgumentParser(description="calibrate the mdetr not-in-view threshold")
    ap.add_argument("--weights", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--images", type=int, default=300)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--max-present-refused", type=float, default=0.02,
                    help="largest fraction of true instructions the threshold may refuse (default 0.02; "
                         "a negative value maximises absent refused − present refused instead)")
    args = ap.parse_args()

    import torch
    from safetensors.torch import load_file, save_file

    from cell.core.text.encoder import TextEncoder, TextEncoderConfig
    from cell.plugins.grounding.mdetr.checkpoint import load_weights, read_metadata
    from cell.plugins.grounding.mdetr.data import GroundingData
    from cell.core.datasets.examples import load_examples

    torch.set_num_threads(args.threads)
    model, cfg, meta = load_weights(args.weights)
    enc = TextEncoder(TextEncoderConfig(model=meta.get("text_model", "minilm"), max_tokens=cfg.num_token_slots)).load()
    data = GroundingData(load_examples(args.data, limit=args.images), cfg.image_size, enc, cfg.num_token_slots)
    absent, present = collect_scores(model, data, list(range(len(data))))
    t, a, p = best_threshold(absent, present, None if args.max_present_refused < 0 else args.max_present_refused)
    meta = read_metadata(args.weights)
    meta["min_score"] = f"{t:.3f}"
    meta["min_score_calibration"] = json.dumps({"data": str(args.data), "images": len(data), "absent_refused": a,
                                                "present_refused": p})
    save_file(load_file(args.weights), str(Path(args.weights)), metadata=meta)
    sys.stdout.write(json.dumps({"min_score": round(t, 3), "absent_refused": a, "present_refused": p,
                                 "images": len(data)}) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The paper's Table I for a grounding model: COCO AP, AP50, AP75 (pycocotools) over the target
and base boxes, plus precision@1 per role.

Protocol (docs/mdetr.md): each (image, instruction) contributes two ground-truth boxes, the
target (category 1) and the base (category 2), visible boxes from the datagen annotations. The
system under test contributes, per role, the one box it would hand to the pose stage, scored
with its confidence (for mdetr the margin of the role score over the strongest remaining
alternative, ``RoleDecision.confidence``) — the detections are exactly the system's output, no
extra candidates.
COCO's AP averages over IoU 0.50:0.95 and the two categories. precision@1: the fraction of
images whose chosen box has IoU ≥ 0.5 with the ground truth of that role.
"""

from __future__ import annotations

import contextlib
import io
from typing import Any, Sequence

import numpy as np
import structlog

from cell.core.data.grounding import box_iou

log = structlog.get_logger(__name__)

ROLES = ("target", "base")
CATEGORY = {"target": 1, "base": 2}


def table_one(gts: Sequence[dict[str, np.ndarray]], preds: Sequence[dict[str, tuple[np.ndarray, float] | None]],
              sizes: Sequence[tuple[int, int]]) -> dict[str, float]:
    """Metrics from per-image ground truth (role → xyxy px) and predictions (role → (xyxy px,
    score) or None when the system grounded nothing). Keys ``AP``, ``AP50``, ``AP75``,
    ``p_at_1_target``, ``p_at_1_base`` (0..1) and ``n_images``."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    images, anns, dets = [], [], []
    hits = {r: 0 for r in ROLES}
    for i, (g, p, (w, h)) in enumerate(zip(gts, preds, sizes)):
        images.append({"id": i, "width": int(w), "height": int(h)})
        for r in ROLES:
            b = np.asarray(g[r], float)
            anns.append({"id": len(anns) + 1, "image_id": i, "category_id": CATEGORY[r], "iscrowd": 0,
                         "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]], "area": float((b[2] - b[0]) * (b[3] - b[1]))})
            if p is not None and p.get(r) is not None:
                pb, sc = p[r]
                pb = np.asarray(pb, float)
                dets.append({"image_id": i, "category_id": CATEGORY[r], "score": float(sc),
                             "bbox": [pb[0], pb[1], pb[2] - pb[0], pb[3] - pb[1]]})
                if box_iou(pb, b) >= 0.5:
                    hits[r] += 1
    n = len(images)
    out = {"p_at_1_target": hits["target"] / max(n, 1), "p_at_1_base": hits["base"] / max(n, 1), "n_images": n}
    if not dets:
        out.update(AP=0.0, AP50=0.0, AP75=0.0)
        return out
    gt = COCO()
    gt.dataset = {"images": images, "annotations": anns,
                  "categories": [{"id": 1, "name": "target"}, {"id": 2, "name": "base"}]}
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        dt = gt.loadRes(dets)
        ev = COCOeval(gt, dt, "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    out.update(AP=max(float(ev.stats[0]), 0.0), AP50=max(float(ev.stats[1]), 0.0), AP75=max(float(ev.stats[2]), 0.0))
    return out


def predict_model(model: Any, data: Any, indices: Sequence[int] | None = None, batch_size: int = 32
                  ) -> list[dict[str, tuple[np.ndarray, float]]]:
    """Run the network over ``data`` (:class:`~cell.plugins.grounding.mdetr.data.GroundingData`)
    and return per image role → (xyxy px of the original size, role score)."""
    import torch

    from cell.plugins.grounding.mdetr.roles import predict_roles

    idx = list(range(len(data))) if indices is None else list(indices)
    was_training = model.training
    model.eval()
    res: list[dict[str, tuple[np.ndarray, float]]] = []
    with torch.no_grad():
        for s in range(0, len(idx), batch_size):
            chunk = idx[s:s + batch_size]
            images, feats, mask, _ = data.batch(chunk)
            out = model(model.normalize_images(images), feats, mask)
            for b, i in enumerate(chunk):
                ex = data.examples[i]
                dec = predict_roles(out, b, data.text[i][1])
                scale = np.array([ex.width, ex.height, ex.width, ex.height], float)
                res.append({r: (dec[r].best.box_xyxy * scale, dec[r].confidence()) for r in ROLES})
    model.train(was_training)
    return res


def evaluate_model(model: Any, data: Any, indices: Sequence[int] | None = None) -> dict[str, float]:
    """Table I of ``model`` on ``data`` (all images, or ``indices``)."""
    idx = list(range(len(data))) if indices is None else list(indices)
    preds = predict_model(model, data, idx)
    exs = [data.examples[i] for i in idx]
    return table_one([e.boxes for e in exs], preds, [(e.width, e.height) for e in exs])


def refusal_rates(model: Any, data: Any, indices: Sequence[int] | None = None, min_score: float = 0.3,
                  batch_size: int = 32) -> dict[str, float]:
    """How the ``min_score`` rule behaves: ``absent_refused`` — fraction of absent-referent captions
    (:func:`~cell.plugins.grounding.mdetr.data.absent_variant`) whose replaced role scores below
    ``min_score`` (→ NothingGrounded, correct); ``present_refused`` — fraction of the original
    captions where a role scores below it (a false refusal)."""
    from cell.plugins.grounding.mdetr.calibrate import collect_scores

    idx = list(range(len(data))) if indices is None else list(indices)
    absent, present = collect_scores(model, data, idx, batch_size)
    n = max(len(idx), 1)
    return {"absent_refused": float((absent < min_score).sum()) / n,
            "present_refused": float((present < min_score).sum()) / n}

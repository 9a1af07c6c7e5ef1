"""The paper's Table I for the mdetr network during training: its predictions scored with
:func:`cell.core.metrics.table_one` (COCO AP, AP50, AP75 over the target and base boxes, plus
precision@1 per role).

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

from typing import Any, Sequence, cast

import numpy as np
import structlog

from cell.core.metrics import ROLES, table_one

log = structlog.get_logger(__name__)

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
    # every role has a prediction here; table_one also takes None for a role grounded to nothing
    scored = cast(list[dict[str, tuple[np.ndarray, float] | None]], preds)
    return table_one([e.boxes for e in exs], scored, [(e.width, e.height) for e in exs])


def refusal_rates(model: Any, data: Any, indices: Sequence[int] | None = None, min_score: float = 0.3,
                  batch_size: int = 32) -> dict[str, float]:
    """How the ``min_score`` rule behaves: ``absent_refused`` — fraction of absent-referent captions
    (:func:`~cell.core.datasets.examples.absent_variant`) whose replaced role scores below
    ``min_score`` (→ NothingGrounded, correct); ``present_refused`` — fraction of the original
    captions where a role scores below it (a false refusal)."""
    from cell.plugins.grounding.mdetr.calibrate import collect_scores

    idx = list(range(len(data))) if indices is None else list(indices)
    absent, present = collect_scores(model, data, idx, batch_size)
    n = max(len(idx), 1)
    return {"absent_refused": float((absent < min_score).sum()) / n,
            "present_refused": float((present < min_score).sum()) / n}

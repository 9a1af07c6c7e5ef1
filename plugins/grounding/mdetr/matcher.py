"""Hungarian matching of queries to ground-truth boxes with MDETR's costs.

C = 5·L1(boxes) + 1·(−Σ_j softmax(logits)_j · positive_map_j) + 2·(−GIoU), solved per image
with :func:`scipy.optimize.linear_sum_assignment`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from cell.plugins.grounding.mdetr.box_ops import box_cxcywh_to_xyxy, generalized_box_iou


class HungarianMatcher:
    """One-to-one assignment of predictions to targets (``cost_class``/``cost_bbox``/``cost_giou``
    = 1/5/2 as in MDETR)."""

    def __init__(self, cost_class: float = 1.0, cost_bbox: float = 5.0, cost_giou: float = 2.0) -> None:
        self.cost_class, self.cost_bbox, self.cost_giou = cost_class, cost_bbox, cost_giou

    @torch.no_grad()
    def __call__(self, outputs: dict[str, Any], targets: list[dict[str, Tensor]]) -> list[tuple[Tensor, Tensor]]:
        """``outputs``: ``pred_logits`` B×Q×(S+1), ``pred_boxes`` B×Q×4; ``targets[b]``: ``boxes``
        n×4 (cx, cy, w, h normalised) and ``positive_map`` n×(S+1) (rows sum to 1). Returns per
        image (query indices, target indices), int64."""
        B, Q = outputs["pred_logits"].shape[:2]
        prob = outputs["pred_logits"].flatten(0, 1).softmax(-1)
        boxes = outputs["pred_boxes"].flatten(0, 1)
        sizes = [len(t["boxes"]) for t in targets]
        if sum(sizes) == 0:
            empty = torch.zeros(0, dtype=torch.int64)
            return [(empty, empty) for _ in targets]
        tgt_boxes = torch.cat([t["boxes"] for t in targets])
        tgt_pos = torch.cat([t["positive_map"] for t in targets])
        c_class = -(prob @ tgt_pos.T)
        c_bbox = torch.cdist(boxes, tgt_boxes, p=1)
        c_giou = -generalized_box_iou(box_cxcywh_to_xyxy(boxes), box_cxcywh_to_xyxy(tgt_boxes))
        C = (self.cost_bbox * c_bbox + self.cost_class * c_class + self.cost_giou * c_giou)
        C = C.view(B, Q, -1).cpu().numpy()
        out = []
        start = 0
        for b, n in enumerate(sizes):
            if n == 0:
                out.append((torch.zeros(0, dtype=torch.int64), torch.zeros(0, dtype=torch.int64)))
                continue
            i, j = linear_sum_assignment(np.nan_to_num(C[b, :, start:start + n], nan=1e6))
            out.append((torch.as_tensor(i, dtype=torch.int64), torch.as_tensor(j, dtype=torch.int64)))
            start += n
        return out

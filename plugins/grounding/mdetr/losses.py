"""MDETR's set criterion, plus the two additions of the shipped model (docs/mdetr.md).

Per decoder layer (the last and every auxiliary one, each with its own Hungarian matching):

* ``loss_ce`` — soft token prediction: soft cross-entropy between the query's distribution over
  token slots + no-object and the matched box's normalised positive map (unmatched queries:
  one-hot no-object, weighted ``eos_coef``), summed and divided by the number of boxes;
* ``loss_contrastive_align`` — InfoNCE between L2-normalised query and token projections
  (τ = 0.07), box→token and token→box averaged, divided by the number of boxes;
* ``loss_bbox`` — L1 on (cx, cy, w, h); ``loss_giou`` — 1 − GIoU.

Additions: ``loss_enc`` (query selection: focal objectness of the encoder image tokens, positive
at the cell holding each visible block's centre, plus L1 + GIoU of that cell's box proposal —
all blocks, not only the referred ones, i.e. "detect every block") and ``loss_role`` (cross-
entropy of the per-token role tagger, :mod:`.roles`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor
from torch.nn import functional as F

from cell.plugins.grounding.mdetr.box_ops import box_cxcywh_to_xyxy, generalized_box_iou
from cell.plugins.grounding.mdetr.matcher import HungarianMatcher


@dataclass(frozen=True)
class LossWeights:
    """MDETR's weights (CE 1, L1 5, GIoU 2, align 1) and ours (encoder proposals, roles)."""

    ce: float = 1.0
    bbox: float = 5.0
    giou: float = 2.0
    align: float = 1.0
    enc: float = 1.0
    role: float = 1.0


def sigmoid_focal_loss(logits: Tensor, targets: Tensor, alpha: float = 0.25, gamma: float = 2.0) -> Tensor:
    """Element-wise focal loss (RetinaNet), summed."""
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    pt = p * targets + (1 - p) * (1 - targets)
    loss = ce * (1 - pt) ** gamma
    loss = (alpha * targets + (1 - alpha) * (1 - targets)) * loss
    return loss.sum()


class SetCriterion:
    """Computes the weighted loss dict of :class:`~cell.plugins.grounding.mdetr.model.MDETR` outputs.

    ``targets[b]``: ``boxes`` n×4 normalised (cx, cy, w, h) of the referred blocks,
    ``positive_map`` n×(S+1) float (rows sum to 1 over the phrase's tokens), ``all_boxes`` m×4
    every visible block (for ``loss_enc``), ``roles`` L int64 token tags (0 other, 1 target,
    2 base, −100 padding).
    """

    def __init__(self, eos_coef: float = 0.1, temperature: float = 0.07, weights: LossWeights = LossWeights(),
                 matcher: HungarianMatcher | None = None) -> None:
        self.eos_coef = eos_coef
        self.temperature = temperature
        self.w = weights
        self.matcher = matcher or HungarianMatcher()

    # -- per-layer terms -----------------------------------------------------------------------
    def _layer(self, out: dict[str, Any], targets: list[dict[str, Tensor]], text_mask: Tensor,
               num_boxes: float) -> dict[str, Tensor]:
        idx = self.matcher(out, targets)
        logits = out["pred_logits"]
        B, Q, S1 = logits.shape
        batch_i = torch.cat([torch.full_like(q, b) for b, (q, _) in enumerate(idx)])
        query_i = torch.cat([q for q, _ in idx])
        tgt_pos = torch.cat([t["positive_map"][j] for t, (_, j) in zip(targets, idx)])
        tgt_box = torch.cat([t["boxes"][j] for t, (_, j) in zip(targets, idx)])

        target_sim = torch.zeros_like(logits)
        target_sim[..., -1] = 1.0
        target_sim[batch_i, query_i] = tgt_pos
        weight = torch.full((B, Q), self.eos_coef, device=logits.device)
        weight[batch_i, query_i] = 1.0
        loss_ce = (-(F.log_softmax(logits, -1) * target_sim).sum(-1) * weight).sum() / num_boxes

        src_box = out["pred_boxes"][batch_i, query_i]
        loss_bbox = F.l1_loss(src_box, tgt_box, reduction="sum") / num_boxes
        giou = torch.diag(generalized_box_iou(box_cxcywh_to_xyxy(src_box), box_cxcywh_to_xyxy(tgt_box)))
        loss_giou = (1 - giou).sum() / num_boxes

        # contrastive alignment
        pq, pt = out["proj_queries"], out["proj_tokens"]
        L = pt.shape[1]
        sim = torch.einsum("bqc,blc->bql", pq, pt) / self.temperature
        pos = torch.zeros(B, Q, L, dtype=torch.bool, device=sim.device)
        pos[batch_i, query_i] = tgt_pos[:, :L] > 0
        tm = text_mask[:, None, :].expand(B, Q, L)
        neg_inf = torch.finfo(sim.dtype).min
        sim_t = sim.masked_fill(~tm, neg_inf)
        pos_f = pos.float()
        n_pos_q = pos_f.sum(2)
        b2t = -(sim_t.masked_fill(~pos, 0).sum(2)) / n_pos_q.clamp(min=1) + torch.logsumexp(sim_t, dim=2)
        b2t = (b2t * (n_pos_q > 0)).sum()
        n_pos_t = pos_f.sum(1)
        t2b = -(sim.masked_fill(~pos, 0).sum(1)) / n_pos_t.clamp(min=1) + torch.logsumexp(sim, dim=1)
        t2b = (t2b * (n_pos_t > 0)).sum()
        loss_align = (b2t + t2b) / 2 / num_boxes
        return {"loss_ce": loss_ce, "loss_bbox": loss_bbox, "loss_giou": loss_giou,
                "loss_contrastive_align": loss_align}

    def _encoder(self, enc: dict[str, Tensor], targets: list[dict[str, Tensor]], hw: tuple[int, int]) -> Tensor:
        h, w = hw
        scores, boxes = enc["scores"], enc["boxes"]
        labels = torch.zeros_like(scores)
        bi, ci, gt = [], [], []
        for b, t in enumerate(targets):
            ab = t["all_boxes"]
            if len(ab) == 0:
                continue
            cx = (ab[:, 0] * w).long().clamp(0, w - 1)
            cy = (ab[:, 1] * h).long().clamp(0, h - 1)
            cell = cy * w + cx
            bi.append(torch.full_like(cell, b))
            ci.append(cell)
            gt.append(ab)
        if not bi:
            return scores.sum() * 0
        bi_t, ci_t, gt_t = torch.cat(bi), torch.cat(ci), torch.cat(gt)
        labels[bi_t, ci_t] = 1.0
        n = max(float(len(gt_t)), 1.0)
        focal = sigmoid_focal_loss(scores, labels) / n
        src = boxes[bi_t, ci_t]
        l1 = F.l1_loss(src, gt_t, reduction="sum") / n
        giou = (1 - torch.diag(generalized_box_iou(box_cxcywh_to_xyxy(src), box_cxcywh_to_xyxy(gt_t)))).sum() / n
        return 2.0 * focal + self.w.bbox * l1 + self.w.giou * giou

    # -- total -------------------------------------------------------------------------------------
    def __call__(self, outputs: dict[str, Any], targets: list[dict[str, Tensor]]) -> tuple[Tensor, dict[str, float]]:
        """Return (weighted total loss, dict of the unweighted last-layer terms and the total)."""
        num_boxes = max(float(sum(len(t["boxes"]) for t in targets)), 1.0)
        text_mask = outputs["text_mask"]
        layers = [outputs] + list(outputs.get("aux_outputs", []))
        total = outputs["pred_logits"].new_zeros(())
        logs: dict[str, float] = {}
        for k, out in enumerate(layers):
            terms = self._layer(out, targets, text_mask, num_boxes)
            total = total + (self.w.ce * terms["loss_ce"] + self.w.bbox * terms["loss_bbox"]
                             + self.w.giou * terms["loss_giou"] + self.w.align * terms["loss_contrastive_align"])
            if k == 0:
                logs.update({n: float(v.detach()) for n, v in terms.items()})
        if "enc_outputs" in outputs:
            le = self._encoder(outputs["enc_outputs"], targets, outputs["feature_hw"])
            total = total + self.w.enc * le
            logs["loss_enc"] = float(le.detach())
        if "role_logits" in outputs:
            rl = outputs["role_logits"]
            roles = torch.stack([t["roles"][: rl.shape[1]] for t in targets])
            lr = F.cross_entropy(rl.flatten(0, 1), roles.flatten(), ignore_index=-100)
            total = total + self.w.role * lr
            logs["loss_role"] = float(lr.detach())
        logs["loss"] = float(total.detach())
        return total, logs

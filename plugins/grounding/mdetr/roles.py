"""Which predicted box is the target and which the base.

Choice (docs/mdetr.md): **a span head**. MDETR's soft-token head already says which *tokens* a
box belongs to; a per-token role tagger on the encoder's text memory (``role_embed``: other /
target / base, trained with cross-entropy from the datagen's phrase spans) says which tokens
form the target phrase and which the base phrase. The role score of a query is

    score_q(r) = Σ_j p_q(j) · P(role_j = r),

the query's probability mass on the tokens of role r (no-object mass counts for nothing), in
[0, 1]. The target is the best query for "target", the base the best other query for "base".
Because the tagger reads the contextual language-model features, it follows the sentence
structure ("X is the base: put Y on it") instead of word order, and needs no hand parser.
Models without a role head (published checkpoints) take the role token masks from given
character spans (:func:`role_probs_from_spans`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from cell.plugins.grounding.mdetr.box_ops import box_cxcywh_to_xyxy, box_iou

ROLE_INDEX = {"target": 1, "base": 2}
FAILED_CHECK_FACTOR = 1e-4
"""The confidence of a role decision is scaled by this for each named check its chosen candidate
fails (:meth:`RoleDecision.confidence`). Small enough that such decisions (about half of them
wrong) rank below every other: chosen on data/dev among 0.1, 0.01, 1e-3, 1e-4, 1e-6 (
AP50 0.98458 at 0.1 → 0.98511 at 1e-4, with :data:`UNMEASURED_FACTOR` 1e-3)."""
UNMEASURED_FACTOR = 1e-3
"""The confidence of a role decision is scaled by this when depth could not measure the chosen
box's block as a single block (:attr:`RoleDecision.measured`): its box may cover several (on
data/dev about 1 in 10 such boxes is wrong, against 1 in 300 of the measured ones). Chosen on
data/dev among 0.1, 0.01, 1e-3, 1e-4."""


@dataclass(frozen=True)
class RoleCandidate:
    """One query as a candidate for a role: normalised xyxy box and role score."""

    query: int
    box_xyxy: np.ndarray
    score: float


@dataclass(frozen=True)
class RoleDecision:
    """The chosen candidate of a role, the ranked alternatives (distinct boxes, best first),
    and the character span of the role's phrase as the tagger read it (None if no token).
    ``color`` / ``color_fit``: the colour the phrase names and whether a candidate shows it
    (None when not verified, see :mod:`cell.plugins.grounding.mdetr.attributes`). ``pool``: all
    distinct boxes ranked by this role's score, the other role's choice included (empty = best
    and alternatives), for a joint re-decision of both roles. ``type_name`` / ``type_fit``: the
    block type the phrase names and whether the chosen block's measured size fits it (None when
    not verified); ``relation_fit``: whether the chosen block lies on the side of an anchor its
    phrase's spatial relation names (None when not verified). ``measured``: whether depth
    measured the chosen box's block as one block of some type (False: no clean region, or a
    region no single type fits — blocks piled or touching; None without depth)."""

    best: RoleCandidate
    alternatives: tuple[RoleCandidate, ...]
    span: tuple[int, int] | None
    color: str | None = None
    color_fit: bool | None = None
    pool: tuple[RoleCandidate, ...] = ()
    type_name: str | None = None
    type_fit: bool | None = None
    relation_fit: bool | None = None
    measured: bool | None = None
    type_in_view: bool | None = None
    """False when depth measured every block among the role's candidates and none fits
    ``type_name`` (the named type is not in view); None when not decidable or no type named."""
    peers: tuple[RoleCandidate, ...] = ()
    """Other blocks that satisfy everything the role's phrase says as surely as the chosen one
    (the colour its box shows, the type depth measures, the relation depth shows; a phrase the
    rule reader reads whole): the phrase fits them equally, whatever the network's scores."""

    def candidates(self) -> tuple[RoleCandidate, ...]:
        """``pool`` when it is known, else the best and the alternatives."""
        return self.pool or (self.best, *self.alternatives)

    def failed_checks(self) -> int:
        """How many of the checks the role's phrase calls for the chosen candidate fails: a named
        colour its box does not show, a named type its size does not fit, a named relation it
        does not satisfy (0 when nothing was verified)."""
        return (int(self.color is not None and self.color_fit is not True) + int(self.type_fit is False)
                + int(self.relation_fit is False))

    def confidence(self) -> float:
        """How sure the decision is, in [0, 1]: the best candidate's role score minus that of
        the strongest remaining alternative (the ambiguity margin; the alternatives are only
        candidates that also satisfy the role's checks), times :data:`FAILED_CHECK_FACTOR` for
        each check the chosen candidate fails (:meth:`failed_checks`; on data/dev about half
        of such decisions were wrong, against 1 % overall), and by :data:`UNMEASURED_FACTOR` when
        depth could not measure its block as one block (``measured`` False; on data/dev 13 of
        114 such boxes were wrong). Ranks the boxes for AP."""
        rival = max((a.score for a in self.alternatives), default=0.0)
        margin = min(max(self.best.score - rival, 0.0), 1.0)
        unmeasured = UNMEASURED_FACTOR if self.measured is False else 1.0
        return float(margin * FAILED_CHECK_FACTOR ** self.failed_checks() * unmeasured)


def role_probs_from_spans(offsets: np.ndarray, spans: dict[str, tuple[int, int]], L: int) -> Tensor:
    """L×3 role probabilities from known character spans (one-hot)."""
    from cell.core.text.encoder import span_token_mask
    p = torch.zeros(L, 3)
    p[:, 0] = 1
    for role, idx in ROLE_INDEX.items():
        if role in spans:
            m = torch.from_numpy(span_token_mask(offsets[:L], spans[role]))
            p[: len(m)][m] = torch.nn.functional.one_hot(torch.tensor(idx), 3).float()
    return p


def role_scores(pred_logits: Tensor, role_probs: Tensor, text_mask: Tensor) -> Tensor:
    """Q×2 scores (target, base) of one image: ``pred_logits`` Q×(S+1), ``role_probs`` L×3,
    ``text_mask`` L."""
    prob = pred_logits.softmax(-1)
    L = role_probs.shape[0]
    rp = role_probs * text_mask[:, None].float()
    return prob[:, :L] @ rp[:, 1:]


def phrase_span(role_probs: Tensor, text_mask: Tensor, offsets: np.ndarray, role: str) -> tuple[int, int] | None:
    """[start, end) characters covered by the tokens tagged ``role`` (argmax)."""
    tags = role_probs.argmax(-1).numpy()
    idx = [j for j in range(len(tags)) if text_mask[j] and tags[j] == ROLE_INDEX[role]
           and j < len(offsets) and offsets[j][1] > offsets[j][0]]
    if not idx:
        return None
    return int(min(offsets[j][0] for j in idx)), int(max(offsets[j][1] for j in idx))


def _ranked(scores: Tensor, boxes_xyxy: Tensor, exclude: int | None, iou_dup: float = 0.5,
            iou: np.ndarray | None = None) -> list[RoleCandidate]:
    """Queries by decreasing score, skipping ``exclude`` and boxes overlapping a kept one by more
    than ``iou_dup`` (``iou``: the Q×Q IoU matrix, computed when not given)."""
    if iou is None:
        iou = box_iou(boxes_xyxy, boxes_xyxy)[0].detach().cpu().numpy()
    sc = scores.detach().cpu().numpy()
    bx = boxes_xyxy.detach().cpu().numpy()
    kept: list[RoleCandidate] = []
    kept_q: list[int] = []
    for q in np.argsort(-sc, kind="stable").tolist():
        if q == exclude or (kept_q and float(iou[q, kept_q].max()) > iou_dup):
            continue
        kept.append(RoleCandidate(int(q), bx[q].copy(), float(sc[q])))
        kept_q.append(q)
    return kept


def assign_roles(pred_logits: Tensor, pred_boxes: Tensor, role_probs: Tensor, text_mask: Tensor,
                 offsets: np.ndarray) -> dict[str, RoleDecision]:
    """Decide target and base of one image (tensors without batch dimension; boxes normalised
    cxcywh). The base never reuses the target's query."""
    sc = role_scores(pred_logits, role_probs, text_mask)
    boxes = box_cxcywh_to_xyxy(pred_boxes).clamp(0, 1)
    iou = box_iou(boxes, boxes)[0].detach().cpu().numpy()
    out: dict[str, RoleDecision] = {}
    tgt = _ranked(sc[:, 0], boxes, None, iou=iou)
    out["target"] = RoleDecision(tgt[0], tuple(tgt[1:]), phrase_span(role_probs, text_mask, offsets, "target"),
                                 pool=tuple(tgt))
    base = _ranked(sc[:, 1], boxes, tgt[0].query, iou=iou)
    out["base"] = RoleDecision(base[0], tuple(base[1:]), phrase_span(role_probs, text_mask, offsets, "base"),
                               pool=tuple(_ranked(sc[:, 1], boxes, None, iou=iou)))
    return out


def predict_roles(outputs: dict, b: int, offsets: np.ndarray,
                  spans: dict[str, tuple[int, int]] | None = None, text: str | None = None) -> dict[str, RoleDecision]:
    """:func:`assign_roles` for batch row ``b`` of model ``outputs`` (role head, else ``spans``).
    With the instruction ``text`` the role head's tagging is decoded over the text's mentions
    (:func:`cell.plugins.grounding.mdetr.spans.decode_roles`); without it each token keeps the
    tagger's own probabilities (the network alone)."""
    tm = outputs["text_mask"][b]
    if "role_logits" in outputs:
        rp = outputs["role_logits"][b].softmax(-1)
        if text is not None:
            from cell.plugins.grounding.mdetr.spans import decode_roles
            dec = decode_roles(text, rp, tm, offsets)
            if dec is not None:
                rp = role_probs_from_spans(offsets, {"target": (dec.target.start, dec.target.end),
                                                     "base": (dec.base.start, dec.base.end)}, tm.shape[0])
    else:
        if spans is None:
            raise ValueError("this model has no role head: pass the target/base character spans")
        rp = role_probs_from_spans(offsets, spans, tm.shape[0])
    return assign_roles(outputs["pred_logits"][b], outputs["pred_boxes"][b], rp, tm, offsets)

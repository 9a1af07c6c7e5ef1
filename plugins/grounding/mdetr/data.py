"""Adapter from the ``cell datagen`` grounding files to training / evaluation batches.

Reads ``DIR/grounding_<split>.json`` (COCO + MDETR refexp extensions, see
:mod:`cell.core.datagen.coco`); when a split is still being generated, the per-shard
``scene_grounding.json`` files present are merged instead. Images are decoded once, resized to
the network input size and kept in memory as uint8; captions are encoded once by the frozen
text encoder (float16 in memory). Nothing is written into the data folder.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import structlog

from cell.core.datasets.examples import (GroundingExample, absent_variant, read_resized)

log = structlog.get_logger(__name__)

ROLE_TAGS = {"other": 0, "target": 1, "base": 2}


class GroundingData:
    """In-memory images (model size) and text features of a list of examples."""

    def __init__(self, examples: list[GroundingExample], image_size: tuple[int, int], encoder: Any,
                 num_token_slots: int) -> None:
        W, H = image_size
        self.image_size: tuple[int, int] = (W, H)
        self.examples: list[GroundingExample] = []
        self.images = np.zeros((0, H, W, 3), np.uint8)
        self.encoder = encoder
        self.S = num_token_slots
        self.text: list[tuple[np.ndarray, np.ndarray]] = []
        self.negatives: list[tuple[str, str, dict[str, tuple[int, int]], np.ndarray, np.ndarray]] = []
        self.extend(examples)

    def extend(self, examples: list[GroundingExample]) -> int:
        """Add examples whose image ids are new; returns how many were added."""
        have = {e.image_id for e in self.examples}
        new = [e for e in examples if e.image_id not in have]
        if not new:
            return 0
        W, H = self.image_size
        imgs = np.zeros((len(new), H, W, 3), np.uint8)
        for i, ex in enumerate(new):
            imgs[i] = read_resized(ex.path, self.image_size)
            tf = self.encoder.encode([ex.caption])
            n = int(tf.mask[0].sum())
            self.text.append((tf.features[0, :n].numpy().astype(np.float16), tf.offsets[0, :n]))
            role, caption, spans = absent_variant(ex)
            tf = self.encoder.encode([caption])
            n = int(tf.mask[0].sum())
            self.negatives.append((role, caption, spans, tf.features[0, :n].numpy().astype(np.float16),
                                   tf.offsets[0, :n]))
        self.images = np.concatenate([self.images, imgs]) if len(self.images) else imgs
        self.examples += new
        return len(new)

    def __len__(self) -> int:
        return len(self.examples)

    def batch(self, idx: Sequence[int], negative: Sequence[bool] | None = None
              ) -> tuple[Any, Any, Any, list[dict[str, Any]]]:
        """(images B×H×W×3 uint8 tensor, text features B×L×D, text mask B×L, targets).
        ``negative[k]``: use the absent-referent variant of row k (:func:`absent_variant`)."""
        import torch

        neg = list(negative) if negative is not None else [False] * len(idx)
        texts = [(self.negatives[i][3], self.negatives[i][4]) if g else self.text[i] for i, g in zip(idx, neg)]
        L = min(max(t[0].shape[0] for t in texts), self.S)
        D = texts[0][0].shape[1]
        feats = np.zeros((len(idx), L, D), np.float32)
        mask = np.zeros((len(idx), L), bool)
        targets = []
        for k, (i, g) in enumerate(zip(idx, neg)):
            f, off = texts[k]
            n = min(f.shape[0], L)
            feats[k, :n] = f[:n]
            mask[k, :n] = True
            if g:
                role, _, spans, _, _ = self.negatives[i]
                targets.append(make_target(self.examples[i], off[:n], L, self.S, spans=spans, absent=role))
            else:
                targets.append(make_target(self.examples[i], off[:n], L, self.S))
        images = torch.from_numpy(self.images[list(idx)])
        return images, torch.from_numpy(feats), torch.from_numpy(mask), targets


def span_tokens(offsets: np.ndarray, span: tuple[int, int]) -> np.ndarray:
    """Boolean mask of the (non-special) tokens overlapping ``span``."""
    from cell.core.text.encoder import span_token_mask
    return span_token_mask(offsets, span)


def make_target(ex: GroundingExample, offsets: np.ndarray, L: int, S: int,
                spans: dict[str, tuple[int, int]] | None = None, absent: str | None = None) -> dict[str, Any]:
    """Training target of one example: referred boxes (normalised cxcywh), positive maps over
    S+1 slots, all visible boxes, and token role tags padded to L (−100 = padding). ``absent``:
    the role whose phrase names no block in view (its tokens keep their role tag, but no box)."""
    spans = spans or ex.spans
    import torch

    W, H = ex.width, ex.height
    scale = np.array([W, H, W, H], np.float32)

    def cxcywh(b: np.ndarray) -> np.ndarray:
        b = b / scale
        return np.stack([(b[..., 0] + b[..., 2]) / 2, (b[..., 1] + b[..., 3]) / 2,
                         b[..., 2] - b[..., 0], b[..., 3] - b[..., 1]], -1)

    boxes, pmaps = [], []
    roles = np.full(L, -100, np.int64)
    roles[: len(offsets)] = 0
    for role in ("target", "base"):
        m = span_tokens(offsets, spans[role])
        roles[: len(m)][m] = ROLE_TAGS[role]
        if role == absent:
            continue
        pm = np.zeros(S + 1, np.float32)
        if m.any():
            pm[: len(m)][m] = 1.0 / m.sum()
        else:
            pm[S] = 1.0
        boxes.append(cxcywh(ex.boxes[role]))
        pmaps.append(pm)
    return {"boxes": torch.from_numpy(np.stack(boxes).astype(np.float32).reshape(-1, 4)),
            "positive_map": torch.from_numpy(np.stack(pmaps).reshape(-1, S + 1)),
            "all_boxes": torch.from_numpy(cxcywh(ex.all_boxes).astype(np.float32)),
            "roles": torch.from_numpy(roles)}

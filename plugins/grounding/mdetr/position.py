"""DETR's 2-D sine positional encoding of the image tokens (text tokens get zeros, as in MDETR)."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class PositionEmbeddingSine(nn.Module):
    """Normalised sine/cosine encoding of (y, x) over a feature map: ``d/2`` channels each."""

    def __init__(self, num_pos_feats: int, temperature: float = 10000.0) -> None:
        super().__init__()
        self.num_pos_feats = num_pos_feats
        self.temperature = temperature

    def forward(self, h: int, w: int, device: torch.device | None = None) -> Tensor:
        """Return (h·w, 2·num_pos_feats) encodings, row-major like ``flatten(2)``."""
        y = (torch.arange(h, dtype=torch.float32, device=device) + 0.5) / h * 2 * math.pi
        x = (torch.arange(w, dtype=torch.float32, device=device) + 0.5) / w * 2 * math.pi
        dim_t = torch.arange(self.num_pos_feats, dtype=torch.float32, device=device)
        dim_t = self.temperature ** (2 * (dim_t // 2) / self.num_pos_feats)
        px = x[:, None] / dim_t
        py = y[:, None] / dim_t
        px = torch.stack([px[:, 0::2].sin(), px[:, 1::2].cos()], dim=2).flatten(1)
        py = torch.stack([py[:, 0::2].sin(), py[:, 1::2].cos()], dim=2).flatten(1)
        pos = torch.cat([py[:, None, :].expand(h, w, -1), px[None, :, :].expand(h, w, -1)], dim=2)
        return pos.reshape(h * w, -1)


def sine_box_embedding(boxes: Tensor, num_pos_feats: int, temperature: float = 10000.0) -> Tensor:
    """Sine encoding of normalised (cx, cy, w, h) boxes (…, 4) → (…, 4·num_pos_feats) — the
    positional part of the queries chosen by query selection."""
    dim_t = torch.arange(num_pos_feats, dtype=torch.float32, device=boxes.device)
    dim_t = temperature ** (2 * (dim_t // 2) / num_pos_feats)
    p = boxes[..., None] * 2 * math.pi / dim_t
    p = torch.stack([p[..., 0::2].sin(), p[..., 1::2].cos()], dim=-1).flatten(-2)
    return p.flatten(-2)

"""Block-type head: which of the seven block types an ROI shows, from the direct branch's
geometric feature maps (the same maps the language branch queries).

Two strided convolutions (GroupNorm, GELU), global average pooling and a linear layer give
one logit per type of :data:`cell.core.blocks.vocabulary.BLOCK_TYPES`. It is trained in stage 3
on every block ROI with the direct branch frozen, and tells the depth refinement which
symmetries apply and the assembly snapping which catalogue entries exist when the grounded
phrase does not name the type ("the green block", "the piece").
"""

from __future__ import annotations

import torch
from torch import nn


class TypeHead(nn.Module):
    """(geometric maps B×C×G×G) → type logits B×T."""

    def __init__(self, geo_channels: int, n_types: int, dim: int = 64) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(geo_channels, dim, 3, 2, 1), nn.GroupNorm(8, dim), nn.GELU(),
            nn.Conv2d(dim, dim, 3, 2, 1), nn.GroupNorm(8, dim), nn.GELU(),
        )
        self.fc = nn.Linear(dim, n_types)

    def forward(self, geo: torch.Tensor) -> torch.Tensor:  # noqa: D102
        return self.fc(self.net(geo).mean((2, 3)))

"""A small from-scratch CNN backbone (GroupNorm + GELU), CPU-friendly for 64×64 ROIs."""

from __future__ import annotations

import torch
from torch import nn


def conv_gn(cin: int, cout: int, stride: int = 1, groups: int = 8) -> nn.Sequential:
    """3×3 conv (no bias) → GroupNorm → GELU."""
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.GroupNorm(min(groups, cout), cout), nn.GELU())


class Backbone(nn.Module):
    """ROI B×3×R×R (RGB in [0, 1]) → features at strides 2, 4, 8 (``width``, 2·width, 4·width
    channels). R = 64 gives 32², 16², 8² maps."""

    def __init__(self, width: int = 32) -> None:
        super().__init__()
        w = width
        self.stem = conv_gn(3, w // 2, 2)             # /2
        self.s1 = conv_gn(w // 2, w)                  # /2
        self.s2 = nn.Sequential(conv_gn(w, 2 * w, 2), conv_gn(2 * w, 2 * w))        # /4
        self.s3 = nn.Sequential(conv_gn(2 * w, 4 * w, 2), conv_gn(4 * w, 4 * w))    # /8
        self.channels = (w, 2 * w, 4 * w)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Return (f2, f4, f8)."""
        f2 = self.s1(self.stem(x - 0.5))
        f4 = self.s2(f2)
        f8 = self.s3(f4)
        return f2, f4, f8

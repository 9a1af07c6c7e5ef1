"""Geometric head (GDR-Net's "rot head"): upsamples backbone features to the geometric maps —
visible mask (1, logit), normalised object coordinates XYZ (3, x̃ = x/0.1 m + 0.5) and
surface-region logits (n_regions + 1 background)."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from cell.plugins.pose.lanpose.backbone import conv_gn


class GeoHead(nn.Module):
    """(f2, f4, f8) → (features B×C×G×G, mask logit B×1×G×G, xyz B×3×G×G in [0,1],
    region logits B×(n+1)×G×G), G = ``geo_res`` (input/2 or input/4)."""

    def __init__(self, channels: tuple[int, int, int], n_regions: int, geo_res_div: int = 2, dim: int = 32) -> None:
        super().__init__()
        c2, c4, c8 = channels
        self.div = geo_res_div
        self.up1 = conv_gn(c8 + c4, 2 * dim)                          # at /4
        self.up2 = conv_gn(2 * dim + (c2 if geo_res_div == 2 else 0), dim)  # at /2 or /4
        self.out = nn.Conv2d(dim, 1 + 3 + n_regions + 1, 1)
        self.n_regions = n_regions
        self.dim = dim

    def forward(self, f2: torch.Tensor, f4: torch.Tensor, f8: torch.Tensor):  # type: ignore[no-untyped-def]
        x = F.interpolate(f8, scale_factor=2, mode="bilinear", align_corners=False)
        x = self.up1(torch.cat([x, f4], 1))
        if self.div == 2:
            x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
            x = torch.cat([x, f2], 1)
        x = self.up2(x)
        o = self.out(x)
        mask = o[:, :1]
        xyz = torch.sigmoid(o[:, 1:4])
        regions = o[:, 4:]
        return x, mask, xyz, regions

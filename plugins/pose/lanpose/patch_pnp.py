"""Patch-PnP (GDR-Net ``ConvPnPNet``): a CNN that replaces RANSAC-PnP. Input: metric XYZ (3),
image-absolute 2-D coordinates normalised by the image size (2), region attention (softmax over
the non-background regions) and the visible-mask probability (1), all at G×G. Output: the
allocentric 6-D rotation and SITE (δx, δy, δz)."""

from __future__ import annotations

import torch
from torch import nn

from cell.plugins.pose.lanpose.backbone import conv_gn


class PoseRegressor(nn.Module):
    """3 × (conv3×3 s2 + GN + GELU) → 2 FC → two parallel FC heads (rot 6, trans 3).
    Shared by Patch-PnP and the language branch's pose mapping."""

    def __init__(self, cin: int, dim: int, res: int, strides: tuple[int, int, int] = (2, 2, 2)) -> None:
        super().__init__()
        self.convs = nn.Sequential(conv_gn(cin, dim, strides[0]), conv_gn(dim, dim, strides[1]),
                                   conv_gn(dim, dim, strides[2]))
        out_res = res
        for s in strides:
            out_res //= s
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(dim * out_res * out_res, 256), nn.GELU(),
                                nn.Linear(256, 128), nn.GELU())
        self.rot = nn.Linear(128, 6)
        self.trans = nn.Linear(128, 3)
        nn.init.normal_(self.rot.weight, std=0.01)
        nn.init.normal_(self.trans.weight, std=0.01)
        with torch.no_grad():
            self.rot.bias.copy_(torch.tensor([1.0, 0, 0, 0, 1.0, 0]))
            self.trans.bias.copy_(torch.tensor([0.0, 0.0, 0.5]))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """B×cin×res×res → (B×6 rot6d, B×3 site)."""
        h = self.fc(self.convs(x))
        return self.rot(h), self.trans(h)


class PatchPnP(nn.Module):
    """Geometric maps → (rot6d allocentric B×6, SITE B×3)."""

    def __init__(self, n_regions: int, dim: int, res: int) -> None:
        super().__init__()
        self.net = PoseRegressor(3 + 2 + n_regions + 1, dim, res)

    @staticmethod
    def inputs(mask: torch.Tensor, xyz: torch.Tensor, regions: torch.Tensor, coord2d: torch.Tensor) -> torch.Tensor:
        """Concatenate [metric XYZ (m), coord2d, region attention, mask prob] → B×(6+n)×G×G."""
        from cell.plugins.pose.lanpose.config import XYZ_SCALE
        m = torch.sigmoid(mask)
        xyz_m = (xyz - 0.5) * XYZ_SCALE * m
        att = torch.softmax(regions, dim=1)[:, 1:]
        return torch.cat([xyz_m, coord2d, att, m], 1)

    def forward(self, geo: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net(geo)

"""LanPose: the composition of the named modules.

``direct(roi, roi_params, image_size)``: the direct 6D pose regression branch (backbone →
geometric head → Patch-PnP) for any block ROI. ``assembly(geo, text, text_mask)``: the
language-integrated pose mapping branch on the base ROI's geometric maps. ``block_type(geo)``:
the optional block-type head; ``action(text, text_mask)``: the optional action head.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.data.actions import ACTIONS

from cell.plugins.pose.lanpose.backbone import Backbone
from cell.plugins.pose.lanpose.config import ModelConfig
from cell.plugins.pose.lanpose.geo_head import GeoHead
from cell.plugins.pose.lanpose.language import LanguageBranch
from cell.plugins.pose.lanpose.patch_pnp import PatchPnP
from cell.plugins.pose.lanpose.action_head import ActionHead
from cell.plugins.pose.lanpose.type_head import TypeHead


@dataclass
class DirectOutput:
    """Outputs of the direct branch: ``mask`` B×1×G×G logits, ``xyz`` B×3×G×G normalised,
    ``regions`` B×(n+1)×G×G logits, ``rot6d`` B×6 (allocentric), ``site`` B×3 (δx, δy, δz),
    ``geo`` B×C×G×G (the geometric feature maps the language branch queries with)."""

    mask: torch.Tensor
    xyz: torch.Tensor
    regions: torch.Tensor
    rot6d: torch.Tensor
    site: torch.Tensor
    geo: torch.Tensor


def coord2d(roi: torch.Tensor, image_size: torch.Tensor, res: int) -> torch.Tensor:
    """Image-absolute pixel coordinates of an ROI's res×res cells, normalised by the image size:
    B×2×res×res. ``roi`` B×5 (c_x, c_y, s, w, h) px; ``image_size`` B×2 (W, H) px."""
    g = (torch.arange(res, dtype=roi.dtype, device=roi.device) + 0.5) / res - 0.5  # res
    cx, cy, s = roi[:, 0:1], roi[:, 1:2], roi[:, 2:3]
    u = (cx + s * g[None]) / image_size[:, 0:1]  # B×res
    v = (cy + s * g[None]) / image_size[:, 1:2]
    return torch.stack([u[:, None, :].expand(-1, res, -1), v[:, :, None].expand(-1, -1, res)], 1)


class LanPose(nn.Module):
    """The LanPose network (see the module docstring)."""

    def __init__(self, cfg: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone = Backbone(cfg.width)
        self.geo_head = GeoHead(self.backbone.channels, cfg.n_regions, cfg.input_res // cfg.geo_res, dim=cfg.width)
        self.patch_pnp = PatchPnP(cfg.n_regions, cfg.pnp_dim, cfg.geo_res)
        geo_ch = 3 + 2 + cfg.n_regions + 1 + cfg.width
        self.language = LanguageBranch(geo_ch, cfg.geo_res, cfg.text_dim, cfg.lang_dim, cfg.lang_heads, cfg.fusion)
        self.type_head = TypeHead(geo_ch, len(BLOCK_TYPES)) if cfg.type_head else None
        self.action_head = ActionHead(cfg.text_dim, len(ACTIONS)) if cfg.action_head else None

    def direct(self, roi_img: torch.Tensor, roi: torch.Tensor, image_size: torch.Tensor) -> DirectOutput:
        """``roi_img`` B×3×R×R in [0, 1]; ``roi`` B×5 px; ``image_size`` B×2 px."""
        f2, f4, f8 = self.backbone(roi_img)
        feat, mask, xyz, regions = self.geo_head(f2, f4, f8)
        c2 = coord2d(roi, image_size, self.cfg.geo_res)
        pnp_in = PatchPnP.inputs(mask, xyz, regions, c2)
        rot6d, site = self.patch_pnp(pnp_in)
        return DirectOutput(mask, xyz, regions, rot6d, site, torch.cat([pnp_in, feat], 1))

    def assembly(self, geo: torch.Tensor, text: torch.Tensor, text_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Language branch on the base ROI's geometric maps → (rot6d B×6, B×3)."""
        return self.language(geo, text, text_mask)

    def block_type(self, geo: torch.Tensor) -> torch.Tensor:
        """Type head on an ROI's geometric maps → logits B×T (order of BLOCK_TYPES). Raises
        RuntimeError when the model has no type head."""
        if self.type_head is None:
            raise RuntimeError("this LanPose model has no type head (cfg.type_head is False)")
        return self.type_head(geo)

    def action(self, text: torch.Tensor, text_mask: torch.Tensor) -> torch.Tensor:
        """Action head on the instruction's token features → logits B×A (order of ACTIONS).
        Raises RuntimeError when the model has no action head."""
        if self.action_head is None:
            raise RuntimeError("this LanPose model has no action head (cfg.action_head is False)")
        return self.action_head(text, text_mask)

    def direct_modules(self) -> list[nn.Module]:
        """The modules stage 1 trains and stage 2 freezes."""
        return [self.backbone, self.geo_head, self.patch_pnp]

"""Language-integrated 6D pose mapping branch (LanPose §III-D).

Queries: the geometric feature maps of the base ROI (Patch-PnP inputs + geometric-head
features), embedded to ``lang_dim`` at G/2 × G/2 with a learned positional embedding. Keys and
values: the text token features (B×L×text_dim) from the frozen language model. Cross-attention
(multi-head, residual + LayerNorm) fuses them; then three conv layers each followed by GroupNorm
and GELU, two FC layers, and two parallel FC layers for the assembly rotation (6-D) and
translation (3). Ablation ``fusion="concat"``: the masked-mean text feature is broadcast and
concatenated to every query position instead of attending.
"""

from __future__ import annotations

import torch
from torch import nn

from cell.plugins.pose.lanpose.patch_pnp import PoseRegressor


class LanguageBranch(nn.Module):
    """(geometric maps B×C×G×G, text B×L×D, text mask B×L bool) → (rot6d B×6, out3 B×3).

    With ``assembly_param="absolute"`` the outputs are the allocentric 6-D rotation and SITE of
    the assembly pose relative to the base ROI; with ``"relative"`` they are the 6-D rotation
    and translation (/0.1 m) of T_base_assembly.
    """

    def __init__(self, geo_channels: int, geo_res: int, text_dim: int, dim: int = 64, heads: int = 4,
                 fusion: str = "cross_attention") -> None:
        super().__init__()
        self.fusion = fusion
        res = geo_res // 2
        self.embed = nn.Sequential(nn.Conv2d(geo_channels, dim, 3, 2, 1), nn.GroupNorm(8, dim), nn.GELU())
        self.pos = nn.Parameter(torch.zeros(1, res * res, dim))
        nn.init.normal_(self.pos, std=0.02)
        self.text_proj = nn.Linear(text_dim, dim)
        if fusion == "cross_attention":
            self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
            self.norm = nn.LayerNorm(dim)
        else:
            self.mix = nn.Sequential(nn.Conv2d(2 * dim, dim, 1), nn.GELU())
        self.head = PoseRegressor(dim, dim, res, strides=(2, 2, 1))
        self.res = res
        self.dim = dim

    def forward(self, geo: torch.Tensor, text: torch.Tensor, text_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q = self.embed(geo)  # B×d×r×r
        B, d, r, _ = q.shape
        kv = self.text_proj(text)
        if self.fusion == "cross_attention":
            qs = q.flatten(2).transpose(1, 2) + self.pos  # B×r²×d
            a, _ = self.attn(qs, kv, kv, key_padding_mask=~text_mask, need_weights=False)
            fused = self.norm(qs + a).transpose(1, 2).reshape(B, d, r, r)
        else:
            m = text_mask.to(kv.dtype)[..., None]
            pooled = (kv * m).sum(1) / m.sum(1).clamp_min(1.0)
            qs = q + self.pos.transpose(1, 2).reshape(1, d, r, r)
            fused = self.mix(torch.cat([qs, pooled[:, :, None, None].expand(-1, -1, r, r)], 1))
        return self.head(fused)

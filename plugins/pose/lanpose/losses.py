"""Losses (GDR-Net, all weights 1, + LanPose's assembly loss).

L_geom = L1(mask) + L1(XYZ on visible pixels) + CE(regions on visible pixels);
L_pose = point matching of R against the closest symmetric ground truth (model points scaled by
1 / XYZ_SCALE so the loss is in units of 10 cm) + L1(δx, δy) + L1(δz);
L_assembly = the same three pose terms for the assembly pose (paper eq. 2–3);
L_type, L_action = cross-entropies of the block-type and action heads (stage 3, not in the paper).
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

from cell.plugins.pose.lanpose.config import XYZ_SCALE
from cell.plugins.pose.lanpose.rotation import closest_symmetric, rot6d_to_matrix


def geometry_loss(mask_logit: torch.Tensor, xyz: torch.Tensor, regions: torch.Tensor, gt_mask: torch.Tensor,
                  gt_xyz: torch.Tensor, gt_regions: torch.Tensor) -> dict[str, torch.Tensor]:
    """``gt_mask`` B×G×G float {0,1} (visible), ``gt_xyz`` B×3×G×G normalised, ``gt_regions``
    B×G×G long (0 = background). Returns {"mask", "xyz", "region"}."""
    m = gt_mask[:, None]
    n = m.sum().clamp_min(1.0)
    l_mask = (torch.sigmoid(mask_logit) - m).abs().mean()
    l_xyz = ((xyz - gt_xyz).abs() * m).sum() / (3 * n)
    ce = F.cross_entropy(regions, gt_regions, reduction="none")
    l_reg = (ce * gt_mask).sum() / n
    return {"mask": l_mask, "xyz": l_xyz, "region": l_reg}


def point_matching_loss(R_est: torch.Tensor, R_gt: torch.Tensor, points: torch.Tensor, syms: torch.Tensor) -> torch.Tensor:
    """Mean L1 of R̂·x − R̄·x over model points (B×N×3, m) with R̄ the closest symmetric ground
    truth (``syms`` B×K×3×3). Points are scaled by 1/XYZ_SCALE; the L1 is summed over xyz."""
    R_sym = closest_symmetric(R_est, R_gt, syms)
    p = points / XYZ_SCALE
    diff = p @ R_est.transpose(1, 2) - p @ R_sym.transpose(1, 2)
    return diff.abs().sum(-1).mean()


def pose_loss(rot6d: torch.Tensor, site: torch.Tensor, R_gt_allo: torch.Tensor, site_gt: torch.Tensor,
              points: torch.Tensor, syms: torch.Tensor) -> dict[str, torch.Tensor]:
    """Point matching on the allocentric rotation + L1 centre (δx, δy) + L1 depth (δz)."""
    R = rot6d_to_matrix(rot6d)
    return {"pm": point_matching_loss(R, R_gt_allo, points, syms),
            "center": (site[:, :2] - site_gt[:, :2]).abs().sum(-1).mean(),
            "z": (site[:, 2] - site_gt[:, 2]).abs().mean()}


def relative_loss(rot6d: torch.Tensor, trans: torch.Tensor, R_rel_gt: torch.Tensor, t_rel_gt: torch.Tensor,
                  points: torch.Tensor, syms: torch.Tensor) -> dict[str, torch.Tensor]:
    """Ablation ΔP: point matching on R_base_assembly + L1 on t_base_assembly / XYZ_SCALE."""
    R = rot6d_to_matrix(rot6d)
    return {"pm": point_matching_loss(R, R_rel_gt, points, syms),
            "center": (trans - t_rel_gt / XYZ_SCALE).abs().sum(-1).mean(), "z": trans.new_zeros(())}


def type_loss(logits: torch.Tensor, types: torch.Tensor) -> dict[str, torch.Tensor]:
    """Cross-entropy of the type head: ``logits`` B×T, ``types`` B long. Returns {"type"}."""
    return {"type": F.cross_entropy(logits, types.long())}


def action_loss(logits: torch.Tensor, actions: torch.Tensor) -> dict[str, torch.Tensor]:
    """Cross-entropy of the action head: ``logits`` B×A, ``actions`` B long. Returns {"action"}."""
    return {"action": F.cross_entropy(logits, actions.long())}

"""From network outputs to poses (torch, batched), shared by the estimator, evaluation and
validation during training. Poses are egocentric, OpenCV camera frame, metres."""

from __future__ import annotations

import numpy as np
import torch

from cell.plugins.pose.lanpose.config import XYZ_SCALE
from cell.plugins.pose.lanpose.data import crop_rgb
from cell.plugins.pose.lanpose.model import LanPose
from cell.plugins.pose.lanpose.rotation import allo_to_ego, canonical_rotation, rot6d_to_matrix
from cell.plugins.pose.lanpose.translation import roi_from_box, site_to_translation


def prepare_rois(rgb: np.ndarray, boxes_xyxy: list[np.ndarray], res: int, pad_scale: float = 1.5
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """Crop the ROIs of ``boxes_xyxy`` (px) from ``rgb`` (H×W×3 uint8): (B×3×res×res float in
    [0, 1], B×5 ROIs (c_x, c_y, s, w, h) px)."""
    H, W = rgb.shape[:2]
    rois = [roi_from_box(b, pad_scale, max_side=max(W, H)) for b in boxes_xyxy]
    crops = np.stack([crop_rgb(rgb, r, res) for r in rois])
    x = torch.from_numpy(crops).permute(0, 3, 1, 2).float().div_(255.0)
    return x, torch.from_numpy(np.stack(rois)).float()


def to_tensor_batch(rgb_u8: np.ndarray) -> torch.Tensor:
    """B×H×W×3 uint8 → B×3×H×W float in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(rgb_u8)).permute(0, 3, 1, 2).float().div_(255.0)


def decode_direct(rot6d: torch.Tensor, site: torch.Tensor, K: torch.Tensor, roi: torch.Tensor, res: int
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """(allocentric 6-D, SITE) → (R_ego B×3×3, t B×3 m)."""
    t = site_to_translation(site, K, roi, res)
    return allo_to_ego(rot6d_to_matrix(rot6d), t), t


def decode_assembly(model: LanPose, rot6d: torch.Tensor, out3: torch.Tensor, K: torch.Tensor, roi_base: torch.Tensor,
                    R_base: torch.Tensor, t_base: torch.Tensor, base_syms: torch.Tensor | None = None
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """Language-branch outputs → assembly pose (R B×3×3, t B×3 m) in the camera frame.
    Absolute: SITE relative to the base ROI + allocentric rotation; relative (ablation): compose
    the predicted T_base_assembly with the estimated base pose; canonical: the same with the
    base pose first moved to its view-canonical symmetric equivalent (``base_syms`` B×K×3×3,
    the base type's symmetry rotations; None → the base pose as given)."""
    if model.cfg.assembly_param == "absolute":
        return decode_direct(rot6d, out3, K, roi_base, model.cfg.input_res)
    if model.cfg.assembly_param == "canonical" and base_syms is not None:
        R_base = canonical_rotation(R_base, t_base, base_syms)
    R_rel = rot6d_to_matrix(rot6d)
    t_rel = out3 * XYZ_SCALE
    return R_base @ R_rel, t_base + (R_base @ t_rel[:, :, None])[:, :, 0]


@torch.no_grad()
def predict(model: LanPose, roi_imgs: torch.Tensor, rois: torch.Tensor, K: torch.Tensor, image_size: torch.Tensor,
            text: torch.Tensor | None = None, text_mask: torch.Tensor | None = None, base_index: int | None = None,
            base_syms: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Run the direct branch on every ROI (B) and, when ``text`` is given, the language branch on
    ROI ``base_index``. Returns R (B×3×3), t (B×3) and, with text, R_asm (1×3×3), t_asm (1×3),
    plus ``mask_mean`` (B,) the peak visible-mask probability (a confidence proxy), ``mask_prob``
    (B×G×G) and ``xyz`` (B×3×G×G normalised object coordinates) for depth refinement, and the
    language branch's raw outputs ``asm_rot6d``, ``asm_out3`` (to re-decode a relative assembly
    pose on a refined base pose), with a type head ``type_prob`` (B×T, BLOCK_TYPES order) and
    with an action head and text ``action_prob`` (1×A, ACTIONS order). ``base_syms``: 1×K×3×3 symmetry rotations of the base type."""
    out = model.direct(roi_imgs, rois, image_size)
    R, t = decode_direct(out.rot6d, out.site, K, rois, model.cfg.input_res)
    prob = torch.sigmoid(out.mask)
    res: dict[str, torch.Tensor] = {"R": R, "t": t, "mask_mean": prob.flatten(1).amax(1), "mask_prob": prob[:, 0],
                                    "xyz": out.xyz}
    if model.type_head is not None:
        res["type_prob"] = torch.softmax(model.block_type(out.geo), 1)
    if text is not None and base_index is not None:
        b = slice(base_index, base_index + 1)
        r6, o3 = model.assembly(out.geo[b], text, text_mask)
        res["asm_rot6d"], res["asm_out3"] = r6, o3
        if model.action_head is not None:
            res["action_prob"] = torch.softmax(model.action(text, text_mask), 1)
        res["R_asm"], res["t_asm"] = decode_assembly(model, r6, o3, K[b], rois[b], R[b], t[b], base_syms)
    return res

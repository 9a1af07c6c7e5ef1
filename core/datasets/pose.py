"""Pose Dataset: GDR-Net-style zoomed-in ROIs of the target and base blocks with XYZ,
surface-region and mask targets (computed on the fly, see :mod:`cell.core.datagen.targets`),
plus the instruction and the ground-truth assembly pose (LanPose's language branch).

Modes: ``"pair"`` — one item per image with a ``target`` and a ``base`` ROI; ``"instance"``
— one item per visible block (visib_fract ≥ ``min_visib_fract``), for pose pre-training.

ROI dict (per role): ``rgb`` float32 3×in×in in [0, 1]; ``xyz`` 3×out×out normalised per axis
x/extent + 0.5 (0 outside the mask); ``mask`` out×out float (visible mask); ``region`` out×out
int64 (0 bg, 1..R); ``coord2d`` 2×out×out; ``obj_id``; ``extent`` (3, m); ``T_cam_obj``
4×4 (m); ``center`` (2, px) and ``side`` (px) of the ROI; ``bbox`` (4, [x, y, w, h] px, the
box the ROI came from); ``resize_ratio`` = out / side; ``site`` (3,) GDR-Net SITE targets
(δx, δy, δz) = ((oₓ − cₓ)/w, (o_y − c_y)/h, t_z / resize_ratio). The DZI jitter is drawn only
when ``train`` is True (from ``seed`` and the item index, so epochs differ only via ``epoch``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.datagen import bop
from cell.core.datagen import targets as tg
from cell.core.data.actions import ACTIONS
from cell.core.datasets.index import load_split


class PoseDataset(Dataset):
    """Zoomed-in ROIs of split ``split`` of dataset ``root`` (see the module docstring)."""

    def __init__(self, root: str | Path, split: str = "train", *, mode: str = "pair", input_res: int = 64,
                 output_res: int = 64, train: bool = True, seed: int = 0, pad: float = 1.5,
                 scale_ratio: float = 0.25, shift_ratio: float = 0.25, n_regions: int = tg.N_REGIONS,
                 min_visib_fract: float = 0.2) -> None:
        if mode not in ("pair", "instance"):
            raise ValueError(f"mode must be 'pair' or 'instance', got {mode!r}")
        self.index = load_split(root, split)
        self.mode = mode
        self.input_res, self.output_res = int(input_res), int(output_res)
        self.train, self.seed, self.epoch = train, int(seed), 0
        self.pad, self.scale_ratio, self.shift_ratio = pad, scale_ratio, shift_ratio
        self.n_regions = n_regions
        self.items: list[tuple[int, int]] = []  # (image position, gt_id or -1)
        for pos, im in enumerate(self.index.images):
            if mode == "pair":
                self.items.append((pos, -1))
            else:
                infos = self.index.gt_info[(im["scene_id"], im["im_id"])]
                self.items += [(pos, g) for g, inf in enumerate(infos)
                               if inf["visib_fract"] >= min_visib_fract and inf["px_count_visib"] >= 10]

    def set_epoch(self, epoch: int) -> None:
        """Change the DZI jitter stream (call once per epoch)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)

    def _roi(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, sd: Path, im_id: int, gt_id: int,
             gt: dict[str, Any], info: dict[str, Any], rng: np.random.Generator | None) -> dict[str, Any]:
        H, W = depth.shape
        typ = BLOCK_TYPES[int(gt["obj_id"]) - 1]
        T = bop.pose_from_gt(gt)
        bbox = info["bbox_visib"]
        center, side = tg.dzi(bbox, rng, pad=self.pad, scale_ratio=self.scale_ratio, shift_ratio=self.shift_ratio,
                              max_size=float(max(H, W)))
        mask_full = bop.read_mask(sd / "mask_visib" / bop.mask_name(im_id, gt_id))
        roi_rgb = tg.crop(rgb, center, side, self.input_res)
        xyz_m, mask = tg.roi_xyz(depth, mask_full, K, T, center, side, self.output_res)
        ext = tg.extent(typ)
        xyz_n = np.where(mask[..., None], np.clip(xyz_m / ext + 0.5, 0.0, 1.0), 0.0).astype(np.float32)
        region = tg.region_labels(xyz_m, mask, typ, self.n_regions)
        o = K @ T[:3, 3]
        o = o[:2] / o[2]
        w, h = float(bbox[2]), float(bbox[3])
        ratio = self.output_res / side
        site = np.array([(o[0] - center[0]) / w, (o[1] - center[1]) / h, T[2, 3] / ratio], dtype=np.float32)
        return {
            "rgb": torch.from_numpy(np.ascontiguousarray(roi_rgb.transpose(2, 0, 1))).float() / 255.0,
            "xyz": torch.from_numpy(np.ascontiguousarray(xyz_n.transpose(2, 0, 1))),
            "mask": torch.from_numpy(mask.astype(np.float32)),
            "region": torch.from_numpy(region),
            "coord2d": torch.from_numpy(tg.roi_coord2d(center, side, self.output_res, W, H)),
            "obj_id": int(gt["obj_id"]),
            "extent": torch.from_numpy(ext.copy()),
            "T_cam_obj": torch.from_numpy(T.astype(np.float32)),
            "center": torch.tensor(center, dtype=torch.float32),
            "side": float(side),
            "bbox": torch.tensor(bbox, dtype=torch.float32),
            "resize_ratio": float(ratio),
            "site": torch.from_numpy(site),
        }

    def __getitem__(self, i: int) -> dict[str, Any]:
        pos, gt_id = self.items[i]
        im = self.index.images[pos]
        key = (im["scene_id"], im["im_id"])
        gts, infos = self.index.gt[key], self.index.gt_info[key]
        sd = self.index.root / self.index.split / bop.scene_name(im["scene_id"])
        rgb = bop.read_rgb(self.index.root / im["file_name"])
        depth = bop.read_depth(sd / "depth" / f"{im['im_id']:06d}.png", self.index.depth_scale_mm)
        K = np.asarray(im["K"], dtype=np.float64)
        rng = np.random.default_rng([self.seed, self.epoch, i]) if self.train else None
        out: dict[str, Any] = {"image_id": im["id"], "K": torch.tensor(K, dtype=torch.float32)}
        if self.mode == "instance":
            out["roi"] = self._roi(rgb, depth, K, sd, im["im_id"], gt_id, gts[gt_id], infos[gt_id], rng)
            return out
        anns = {a["role"]: a for a in self.index.anns.get(im["id"], []) if a["role"] != "other"}
        for role in ("target", "base"):
            g = anns[role]["gt_id"]
            out[role] = self._roi(rgb, depth, K, sd, im["im_id"], g, gts[g], infos[g], rng)
        out.update({
            "caption": im["caption"],
            "target_span": torch.tensor(anns["target"]["tokens_positive"][0], dtype=torch.int64),
            "base_span": torch.tensor(anns["base"]["tokens_positive"][0], dtype=torch.int64),
            "action": ACTIONS.index(im["action"]),
            "template_id": im["template_id"],
            "T_cam_assembly": torch.tensor(im["T_cam_assembly"], dtype=torch.float32),
        })
        return out

"""Grounding Dataset: image (resized to a low resolution) + caption + target / base boxes +
their character spans + every block's box and category (MDETR-style targets)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from cell.core.datagen import bop
from cell.core.datasets.index import load_split

from cell.core.data.actions import ACTIONS  # noqa: E402  (index = action id)


def _cxcywh(box_xywh: list[float], W: int, H: int) -> list[float]:
    x, y, w, h = box_xywh
    return [(x + w / 2) / W, (y + h / 2) / H, w / W, h / H]


class GroundingDataset(Dataset):
    """Items of split ``split`` of dataset ``root``.

    Each item is a dict: ``image`` float32 3×h×w in [0, 1] (resized to ``size`` = (w, h) px
    with area interpolation; no flips, no geometric augmentation), ``caption`` str,
    ``target_box`` / ``base_box`` (4,) normalised (cx, cy, w, h) of the visible boxes,
    ``target_span`` / ``base_span`` (2,) int64 character spans [start, end), ``boxes`` N×4
    normalised (cx, cy, w, h) of every visible block, ``labels`` (N,) BOP obj_id,
    ``roles`` (N,) 0 other / 1 target / 2 base, ``tokens_positive`` list of span lists,
    ``action`` int (index in :data:`ACTIONS`), ``template_id`` str, ``image_id`` int,
    ``orig_size`` (2,) (H, W).
    """

    def __init__(self, root: str | Path, split: str = "train", *, size: tuple[int, int] = (160, 120)) -> None:
        self.index = load_split(root, split, with_bop=False)
        self.size = (int(size[0]), int(size[1]))

    def __len__(self) -> int:
        return len(self.index.images)

    def __getitem__(self, i: int) -> dict[str, Any]:
        im = self.index.images[i]
        rgb = bop.read_rgb(self.index.root / im["file_name"])
        H, W = rgb.shape[:2]
        small = cv2.resize(rgb, self.size, interpolation=cv2.INTER_AREA)
        anns = self.index.anns.get(im["id"], [])
        role_code = {"other": 0, "target": 1, "base": 2}
        by_role = {a["role"]: a for a in anns if a["role"] != "other"}
        boxes = torch.tensor([_cxcywh(a["bbox"], W, H) for a in anns], dtype=torch.float32).reshape(-1, 4)
        return {
            "image": torch.from_numpy(np.ascontiguousarray(small.transpose(2, 0, 1))).float() / 255.0,
            "caption": im["caption"],
            "target_box": torch.tensor(_cxcywh(by_role["target"]["bbox"], W, H), dtype=torch.float32),
            "base_box": torch.tensor(_cxcywh(by_role["base"]["bbox"], W, H), dtype=torch.float32),
            "target_span": torch.tensor(by_role["target"]["tokens_positive"][0], dtype=torch.int64),
            "base_span": torch.tensor(by_role["base"]["tokens_positive"][0], dtype=torch.int64),
            "boxes": boxes,
            "labels": torch.tensor([a["category_id"] for a in anns], dtype=torch.int64),
            "roles": torch.tensor([role_code[a["role"]] for a in anns], dtype=torch.int64),
            "tokens_positive": [a["tokens_positive"] for a in anns],
            "action": ACTIONS.index(im["action"]) if im["action"] in ACTIONS else -1,
            "template_id": im["template_id"],
            "image_id": im["id"],
            "orig_size": torch.tensor([H, W], dtype=torch.int64),
        }


def collate_grounding(batch: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack fixed-size fields; keep the per-image variable-length ones as lists."""
    out: dict[str, Any] = {}
    for k in batch[0]:
        vals = [b[k] for b in batch]
        if k in ("boxes", "labels", "roles", "tokens_positive", "caption", "template_id"):
            out[k] = vals
        elif isinstance(vals[0], torch.Tensor):
            out[k] = torch.stack(vals)
        else:
            out[k] = torch.tensor(vals)
    return out

"""Shared reading of a ``cell datagen`` split: the COCO grounding file joined with the BOP
scene files, loaded once."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cell.core.datagen import bop
from cell.core.datagen.errors import DatagenError


@dataclass
class SplitIndex:
    """Images (COCO records, sorted by id), their annotations by image id, camera and
    scene_gt / scene_gt_info entries by (scene_id, im_id), and the depth scale (mm)."""

    root: Path
    split: str
    images: list[dict[str, Any]]
    anns: dict[int, list[dict[str, Any]]]
    gt: dict[tuple[int, int], list[dict[str, Any]]]
    gt_info: dict[tuple[int, int], list[dict[str, Any]]]
    depth_scale_mm: float
    width: int
    height: int


def load_split(root: str | Path, split: str, *, with_bop: bool = True) -> SplitIndex:
    """Read ``grounding_<split>.json`` (and the BOP scene files when ``with_bop``)."""
    root = Path(root)
    path = root / f"grounding_{split}.json"
    if not path.exists():
        raise DatagenError(f"{path} not found: not a cell datagen dataset or split {split!r} not generated")
    g = bop.read_json(path)
    cam = bop.read_json(root / "camera.json")
    anns: dict[int, list[dict[str, Any]]] = {}
    for a in g["annotations"]:
        anns.setdefault(a["image_id"], []).append(a)
    gt: dict[tuple[int, int], list[dict[str, Any]]] = {}
    info: dict[tuple[int, int], list[dict[str, Any]]] = {}
    if with_bop:
        for sd in bop.split_scenes(root, split):
            s = int(sd.name)
            for k, v in bop.read_json(sd / "scene_gt.json").items():
                gt[(s, int(k))] = v
            for k, v in bop.read_json(sd / "scene_gt_info.json").items():
                info[(s, int(k))] = v
    images = sorted(g["images"], key=lambda r: r["id"])
    return SplitIndex(root, split, images, anns, gt, info, float(cam["depth_scale"]), int(cam["width"]),
                      int(cam["height"]))

"""COCO-format grounding annotations, extended the way MDETR's referring-expression data are.

Per image (``images``): ``caption`` (the instruction), ``tokens_positive_eval`` (per phrase,
target then base, the list of its character spans [start, end), as MDETR's and mmdet's
referring-expression loaders read it: ``[[[s, e]], [[s, e]]]``), ``action``, ``template_id``, the target /
base scene ids, the 4×4 ground-truth poses ``T_cam_assembly``, ``T_cam_target``,
``T_cam_base`` (metres, OpenCV camera) and ``K``. Per visible block (``annotations``): the
visible box ``bbox`` [x, y, w, h] px, ``category_id`` (BOP obj_id = block type), ``role``
(``target`` / ``base`` / ``other``), ``segmentation`` (the visible mask as COCO uncompressed
RLE), ``tokens_positive`` (the phrase span for target and base,
empty for other blocks), ``phrase``, ``color``, ``block_id``, ``gt_id`` (index into the BOP
``scene_gt`` list of that image) and ``visib_fract``. Every visible block is listed, so
"detect every block" curricula can use the same file. Annotation ids count from 1
(``image_id`` · 64 + ``gt_id`` + 1): pycocotools takes id 0 for "unmatched".
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

import numpy as np

from cell.core.blocks.vocabulary import BLOCK_TYPES

MIN_BOX_PX = 10
"""Blocks with fewer visible pixels get no COCO annotation (they stay in BOP scene_gt)."""


def categories() -> list[dict[str, Any]]:
    """COCO categories: the block types, ids = BOP obj_id."""
    return [{"id": i + 1, "name": t, "supercategory": "block"} for i, t in enumerate(BLOCK_TYPES)]


def _mat(T: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T)]


def image_record(image_id: int, file_name: str, width: int, height: int, task, scene_id: int, im_id: int,  # type: ignore[no-untyped-def]
                 K: np.ndarray, T_cam_target: np.ndarray, T_cam_base: np.ndarray, T_cam_assembly: np.ndarray,
                 face: str | None, seed: int) -> dict[str, Any]:
    """The ``images`` entry of one generated image (``task``: a :class:`cell.core.oracle.Task`)."""
    spans = [[list(task.target_span)] if task.target_span else [], [list(task.base_span)] if task.base_span else []]
    return {"id": int(image_id), "file_name": file_name, "width": int(width), "height": int(height),
            "caption": task.instruction, "dataset_name": "cell", "scene_id": int(scene_id), "im_id": int(im_id),
            "seed": int(seed), "action": task.action, "template_id": task.template_id,
            "target_block_id": int(task.target_id), "base_block_id": int(task.base_id),
            "tokens_positive_eval": spans, "K": _mat(K), "T_cam_target": _mat(T_cam_target),
            "T_cam_base": _mat(T_cam_base), "T_cam_assembly": _mat(T_cam_assembly), "assembly_face": face}


def annotation_records(image_id: int, task, instances: Iterable) -> list[dict[str, Any]]:  # type: ignore[no-untyped-def]
    """``annotations`` of one image: every block with ≥ :data:`MIN_BOX_PX` visible pixels
    (``instances``: :class:`~cell.core.datagen.annotate.InstanceGT` in ``scene_gt`` order)."""
    out = []
    text = task.instruction
    for gt_id, inst in enumerate(instances):
        if inst.px_count_visib < MIN_BOX_PX:
            continue
        if inst.block_id == task.target_id:
            role, span = "target", task.target_span
        elif inst.block_id == task.base_id:
            role, span = "base", task.base_span
        else:
            role, span = "other", None
        x, y, w, h = inst.bbox_visib
        out.append({"id": annotation_id(image_id, gt_id), "image_id": int(image_id), "bbox": [x, y, w, h],
                    "area": int(inst.px_count_visib), "segmentation": rle(inst.mask_visib),
                    "category_id": int(inst.obj_id), "iscrowd": 0, "role": role,
                    "tokens_positive": [list(span)] if span else [], "phrase": text[span[0]:span[1]] if span else "",
                    "color": inst.color, "block_id": int(inst.block_id), "gt_id": gt_id,
                    "visib_fract": round(float(inst.visib_fract), 4), "bbox_obj": list(inst.bbox_obj)})
    return out


def annotation_id(image_id: int, gt_id: int) -> int:
    """The COCO id of block ``gt_id`` (its index in ``scene_gt``) of image ``image_id``; ≥ 1."""
    return int(image_id) * 64 + int(gt_id) + 1


def rle(mask: np.ndarray) -> dict[str, Any]:
    """COCO uncompressed run-length encoding of a boolean H×W ``mask``: ``{"size": [H, W],
    "counts": [...]}``, alternating runs of 0 and 1 in column-major order, starting with 0."""
    m = np.asarray(mask, bool)
    flat = m.T.reshape(-1).astype(np.int8)
    change = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat.size and flat[0]:
        counts = [0] + counts
    return {"size": [int(m.shape[0]), int(m.shape[1])], "counts": [int(c) for c in counts]}


def phrase_spans(image: dict[str, Any]) -> list[tuple[int, int] | None]:
    """(start, end) of the target's and the base's phrase in ``image``'s caption (None where a
    phrase has no span), from ``tokens_positive_eval`` in the MDETR layout (a list of spans per
    phrase) or in the layout of older datasets (one span per phrase)."""
    out: list[tuple[int, int] | None] = []
    for s in (image.get("tokens_positive_eval") or [None, None])[:2]:
        if s and isinstance(s[0], (list, tuple)):
            s = s[0]
        out.append((int(s[0]), int(s[1])) if s else None)
    return (out + [None, None])[:2]


def merge(shard_files: Iterable[Path], split: str) -> dict[str, Any]:
    """One COCO dict from the ``scene_grounding.json`` files of a split (ids stay global)."""
    from cell.core.datagen.bop import read_json
    images: list[dict[str, Any]] = []
    anns: list[dict[str, Any]] = []
    for f in shard_files:
        d = read_json(f)
        images += d["images"]
        anns += d["annotations"]
    images.sort(key=lambda r: r["id"])
    anns.sort(key=lambda r: r["id"])
    return {"info": {"description": f"cell synthetic grounding data, split {split}", "format": "coco+mdetr-refexp"},
            "images": images, "annotations": anns, "categories": categories()}

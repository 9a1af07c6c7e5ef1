"""Per-instance ground truth of one rendered image: poses, visible masks, full silhouettes,
boxes and visible fractions (BOP ``scene_gt`` / ``scene_gt_info`` semantics).

Frames and units: poses ``T_cam_block`` are 4×4 in metres, OpenCV camera; boxes are
[x, y, w, h] in pixels (integer, top-left origin). The full silhouette (BOP ``mask``) is
rasterised from the block mesh projected with the camera matrix — no extra render pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cell.core.blocks.catalog import get_block


@dataclass(frozen=True)
class InstanceGT:
    """Ground truth of one block in one image.

    ``block_id``: scene id; ``obj_id``: BOP object id (type index + 1); ``T_cam_block`` 4×4 m;
    ``mask_visib`` H×W bool; ``bbox_obj`` / ``bbox_visib`` [x, y, w, h] px ([-1]*4 when empty);
    ``px_count_all`` (silhouette pixels, the part the image border cuts off included, as BOP
    counts them on an image grown to three times its size), ``px_count_valid`` (silhouette pixels
    inside the image with a depth measurement), ``px_count_visib``; ``visib_fract`` = visib / all
    (0 when all = 0), so a block half outside the image is half visible.
    """

    block_id: int
    obj_id: int
    type: str
    color: str
    T_cam_block: np.ndarray
    mask_visib: np.ndarray
    bbox_obj: list[int]
    bbox_visib: list[int]
    px_count_all: int
    px_count_valid: int
    px_count_visib: int
    visib_fract: float


def mask_bbox(mask: np.ndarray) -> list[int]:
    """[x, y, w, h] of the true pixels of ``mask``; [-1, -1, -1, -1] when empty."""
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return [-1, -1, -1, -1]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]


def silhouette(block_type: str, T_cam_block: np.ndarray, K: np.ndarray, width: int, height: int,
               margin: tuple[int, int] = (0, 0)) -> tuple[np.ndarray, list[int]]:
    """Full (amodal) silhouette of a block (bool, the image grown by ``margin`` = (mx, my) px
    on every side: (H + 2·my) × (W + 2·mx), image pixel (u, v) at (u + mx, v + my)) and its
    unclipped box [x, y, w, h] in image pixels, from the projected mesh. Points behind the camera
    are ignored."""
    mesh = get_block(block_type).mesh
    mx, my = int(margin[0]), int(margin[1])
    V = mesh.vertices @ T_cam_block[:3, :3].T + T_cam_block[:3, 3]
    mask = np.zeros((height + 2 * my, width + 2 * mx), np.uint8)
    if np.any(V[:, 2] <= 1e-3):
        return mask.astype(bool), [-1, -1, -1, -1]
    uv = (V @ K.T)[:, :2] / V[:, 2:3]
    tri = uv[mesh.faces]  # M×3×2
    a = tri[:, 1] - tri[:, 0]
    b = tri[:, 2] - tri[:, 0]
    area = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    front = tri[area > 0] if np.any(area > 0) else tri
    # pixel centres at (i + 0.5): shift by −0.5 so cv2's integer grid samples centres; 4 bits subpixel
    pts = np.round((front + np.array([mx, my]) - 0.5) * 16).astype(np.int32)
    for t in pts:
        cv2.fillConvexPoly(mask, t, 1, lineType=cv2.LINE_8, shift=4)
    x0, y0 = np.floor(uv.min(axis=0)).astype(int)
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int)
    return mask.astype(bool), [int(x0), int(y0), int(x1 - x0), int(y1 - y0)]


def instance_gt(block_id: int, block_type: str, color: str, T_cam_block: np.ndarray, seg: np.ndarray,
                depth: np.ndarray, body: int, K: np.ndarray) -> InstanceGT:
    """Ground truth of the block with PyBullet ``body`` in segmentation ``seg`` (H×W int)."""
    from cell.core.blocks.vocabulary import type_id
    H, W = seg.shape
    visib = seg == body
    grown, bbox_obj = silhouette(block_type, T_cam_block, K, W, H, margin=(W, H))  # BOP: 3× the image
    inner = grown[H:2 * H, W:2 * W]
    missed = visib & ~inner  # rasterisation and renderer may disagree by a pixel at edges
    full = inner | visib
    n_all = int(np.count_nonzero(grown)) + int(np.count_nonzero(missed))
    n_vis = int(np.count_nonzero(visib))
    n_valid = int(np.count_nonzero(full & (depth > 0)))
    return InstanceGT(block_id=int(block_id), obj_id=type_id(block_type), type=block_type, color=color,
                      T_cam_block=np.asarray(T_cam_block, dtype=np.float64), mask_visib=visib,
                      bbox_obj=bbox_obj if n_all else [-1, -1, -1, -1], bbox_visib=mask_bbox(visib),
                      px_count_all=n_all, px_count_valid=n_valid, px_count_visib=n_vis,
                      visib_fract=float(n_vis / n_all) if n_all else 0.0)

"""Every pose and box metric of the project in one place (metres, degrees).

The definitions follow the BOP toolkit's ``pose_error.py`` and the LanPose / GDR-Net evaluation:

* :func:`add`: mean distance between the model's points under the estimated and the true pose.
* :func:`adi` (ADD-S): for each point of the model under the true pose, the distance to the
  nearest point of the model *surface* under the estimated pose, averaged. The distance is
  computed exactly, point to triangle, on the block's mesh, so no sampling of the estimated
  surface biases it (a nearest-neighbour search among samples overestimates it by about the
  samples' spacing).
* :func:`add_s`: ADD(-S) of a block type: ADI for a block with any symmetry (every block of this
  set has one), ADD otherwise; infinite when the translation error reaches the block's diameter
  (the BOP convention).
* :func:`rotation_error_deg`: the angle to the closest symmetric equivalent of the true rotation.
  A continuous symmetry (cylinder, peg) is handled analytically: the smallest rotation between
  two poses that differ by any rotation about the axis ``a`` is the angle between the axis
  under both poses, ∠(R̂·a, R·a). Discrete symmetries are enumerated.
* :func:`pose_correct`: the five Table II criteria (ADD(-S) < 0.02 / 0.05 / 0.1 d, 2°2cm, 5°5cm).
* :func:`box_iou`: intersection over union of two xyxy boxes (re-exported from the data types).
* :func:`table_one`: the paper's Table I for grounding: COCO AP / AP50 / AP75 (pycocotools) over
  the target and base boxes, each image contributing the one box per role the system would
  hand on, scored with its confidence; precision@1 per role (IoU ≥ 0.5).

Poses are given as rotation (3×3) and translation (3,) in one frame (the camera's, in Table II).
"""

from __future__ import annotations

import contextlib
import io
from functools import lru_cache
from typing import Any, Sequence

import numpy as np

from cell.core.blocks.catalog import get_block
from cell.core.data.grounding import box_iou  # noqa: F401 - one place for the metrics

N_EVAL_POINTS = 500
"""Model points (area-uniform on the mesh surface, fixed seed) the ADD / ADI average runs over."""

__all__ = ["N_EVAL_POINTS", "ROLES", "add", "adi", "add_s", "box_iou", "eval_points", "point_to_mesh",
           "pose_correct", "rotation_error_deg", "table_one"]


@lru_cache(maxsize=None)
def eval_points(block_type: str, n: int = N_EVAL_POINTS, seed: int = 0) -> np.ndarray:
    """n×3 points (block frame, m) sampled area-uniformly on a block type's mesh surface."""
    mesh = get_block(block_type).mesh
    tri = mesh.vertices[mesh.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(tri), size=n, p=area / area.sum())
    a, b = rng.random((2, n, 1))
    flip = (a + b) > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = tri[idx]
    pts = t[:, 0] + a * (t[:, 1] - t[:, 0]) + b * (t[:, 2] - t[:, 0])
    pts.setflags(write=False)
    return pts


def point_to_mesh(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Exact distance (m) of each of ``points`` (n×3) to the triangle mesh (``vertices`` V×3,
    ``faces`` F×3 indices), all in one frame: the minimum over triangles of the distance to the
    closest point of the triangle (its interior, an edge or a corner)."""
    p = np.asarray(points, np.float64)[:, None, :]  # n×1×3
    tri = np.asarray(vertices, np.float64)[np.asarray(faces)]  # F×3×3
    a, b, c = tri[None, :, 0], tri[None, :, 1], tri[None, :, 2]
    ab, ac = b - a, c - a
    n = np.cross(ab, ac)
    nn = (n * n).sum(-1)
    # the projection onto the triangle's plane, in barycentric coordinates
    ap = p - a
    d00, d01, d11 = (ab * ab).sum(-1), (ab * ac).sum(-1), (ac * ac).sum(-1)
    d20, d21 = (ap * ab).sum(-1), (ap * ac).sum(-1)
    den = np.where(nn > 0, d00 * d11 - d01 * d01, 1.0)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    inside = (v >= 0) & (w >= 0) & (v + w <= 1) & (nn > 0)
    plane = np.abs((ap * n).sum(-1)) / np.sqrt(np.where(nn > 0, nn, 1.0))
    best = np.where(inside, plane, np.inf)
    for e0, e1 in ((a, b), (b, c), (c, a)):  # outside the interior the closest point lies on an edge
        e = e1 - e0
        ee = (e * e).sum(-1)
        s = np.clip(((p - e0) * e).sum(-1) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        q = e0 + s[..., None] * e
        best = np.minimum(best, np.linalg.norm(p - q, axis=-1))
    return best.min(axis=1)


def add(R: np.ndarray, t: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, pts: np.ndarray) -> float:
    """ADD (m): mean ‖(R·p + t) − (R_gt·p + t_gt)‖ over the model points ``pts`` (n×3)."""
    R, R_gt = np.asarray(R, np.float64), np.asarray(R_gt, np.float64)
    return float(np.linalg.norm((pts @ R.T + t) - (pts @ R_gt.T + t_gt), axis=1).mean())


def adi(R: np.ndarray, t: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, block_type: str,
        pts: np.ndarray | None = None) -> float:
    """ADI / ADD-S (m) of a block type: the mean over ``pts`` (default :func:`eval_points`) under
    the true pose of the exact distance to the block's mesh under the estimated pose."""
    R, R_gt = np.asarray(R, np.float64), np.asarray(R_gt, np.float64)
    pts = eval_points(block_type) if pts is None else np.asarray(pts, np.float64)
    world = pts @ R_gt.T + np.asarray(t_gt, np.float64)
    local = (world - np.asarray(t, np.float64)) @ R  # into the estimated block frame
    mesh = get_block(block_type).mesh
    return float(point_to_mesh(local, mesh.vertices, mesh.faces).mean())


def add_s(R: np.ndarray, t: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, block_type: str) -> float:
    """ADD(-S) of a block type (m): ADI for a symmetric block, ADD otherwise; ∞ when the
    translation error is at least the block's diameter (BOP)."""
    spec = get_block(block_type)
    if np.linalg.norm(np.asarray(t, np.float64) - np.asarray(t_gt, np.float64)) >= spec.diameter:
        return float("inf")
    if spec.symmetries.discrete or spec.symmetries.continuous:
        return adi(R, t, R_gt, t_gt, block_type)
    return add(R, t, R_gt, t_gt, eval_points(block_type))


def _angle_deg(cos: np.ndarray | float) -> np.ndarray | float:
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def rotation_error_deg(R: np.ndarray, R_gt: np.ndarray, block_type: str) -> float:
    """Rotation error (°) of ``R`` against the closest symmetric equivalent R_gt·S of ``R_gt``
    (see the module docstring: exact for continuous symmetries)."""
    R, R_gt = np.asarray(R, np.float64), np.asarray(R_gt, np.float64)
    sym = get_block(block_type).symmetries
    E = R_gt.T @ R  # the estimate relative to the truth, block frame
    discrete = [np.eye(3)] + [np.asarray(S, np.float64)[:3, :3] for S in sym.discrete]
    if not sym.continuous:
        return float(min(_angle_deg((np.trace(D.T @ E) - 1.0) / 2.0) for D in discrete))
    if len(sym.continuous) > 1:
        raise ValueError(f"{block_type}: more than one continuous symmetry axis is not supported")
    a = sym.continuous[0].axis
    # S = C(θ)·D: ∠(S^T E) = ∠(C(θ)^T · E·D^T), whose minimum over θ is ∠(a, E·D^T·a)
    return float(min(_angle_deg(float(a @ (E @ D.T @ a))) for D in discrete))


def pose_correct(R: np.ndarray, t: np.ndarray, R_gt: np.ndarray, t_gt: np.ndarray, block_type: str) -> dict[str, bool]:
    """The five Table II criteria for one estimate (keys ``add_0.02d``, ``add_0.05d``,
    ``add_0.1d``, ``deg2cm2``, ``deg5cm5``), plus the errors themselves under ``_add`` (m),
    ``_re`` (°) and ``_te`` (m)."""
    d = get_block(block_type).diameter
    e = add_s(R, t, R_gt, t_gt, block_type)
    re = rotation_error_deg(R, R_gt, block_type)
    te = float(np.linalg.norm(np.asarray(t, np.float64) - np.asarray(t_gt, np.float64)))
    return {"add_0.02d": e < 0.02 * d, "add_0.05d": e < 0.05 * d, "add_0.1d": e < 0.1 * d,
            "deg2cm2": re < 2 and te < 0.02, "deg5cm5": re < 5 and te < 0.05,
            "_add": e, "_re": re, "_te": te}  # type: ignore[dict-item]


ROLES = ("target", "base")
CATEGORY = {"target": 1, "base": 2}


def table_one(gts: Sequence[dict[str, np.ndarray]], preds: Sequence[dict[str, tuple[np.ndarray, float] | None]],
              sizes: Sequence[tuple[int, int]]) -> dict[str, float]:
    """Metrics from per-image ground truth (role → xyxy px) and predictions (role → (xyxy px,
    score) or None when the system grounded nothing). Keys ``AP``, ``AP50``, ``AP75``,
    ``p_at_1_target``, ``p_at_1_base`` (0..1) and ``n_images``."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    images: list[dict[str, Any]] = []
    anns: list[dict[str, Any]] = []
    dets: list[dict[str, Any]] = []
    hits = {r: 0 for r in ROLES}
    for i, (g, p, (w, h)) in enumerate(zip(gts, preds, sizes)):
        images.append({"id": i, "width": int(w), "height": int(h)})
        for r in ROLES:
            b = np.asarray(g[r], float)
            anns.append({"id": len(anns) + 1, "image_id": i, "category_id": CATEGORY[r], "iscrowd": 0,
                         "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]], "area": float((b[2] - b[0]) * (b[3] - b[1]))})
            pr = p.get(r) if p is not None else None
            if pr is not None:
                pb, sc = np.asarray(pr[0], float), pr[1]
                dets.append({"image_id": i, "category_id": CATEGORY[r], "score": float(sc),
                             "bbox": [pb[0], pb[1], pb[2] - pb[0], pb[3] - pb[1]]})
                if box_iou(pb, b) >= 0.5:
                    hits[r] += 1
    n = len(images)
    out = {"p_at_1_target": hits["target"] / max(n, 1), "p_at_1_base": hits["base"] / max(n, 1), "n_images": n}
    if not dets:
        out.update(AP=0.0, AP50=0.0, AP75=0.0)
        return out
    gt = COCO()
    gt.dataset = {"images": images, "annotations": anns,
                  "categories": [{"id": 1, "name": "target"}, {"id": 2, "name": "base"}]}
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        dt = gt.loadRes(dets)
        ev = COCOeval(gt, dt, "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    out.update(AP=max(float(ev.stats[0]), 0.0), AP50=max(float(ev.stats[1]), 0.0), AP75=max(float(ev.stats[2]), 0.0))
    return out

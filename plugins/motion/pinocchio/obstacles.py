"""Everything else on the table, from the depth image: the obstacles the planner avoids besides
the target and the base.

The pose stage estimates two blocks; a scene has more, and a finger descending beside the base
can land on a third block standing there (measured: a peg 40 mm from the assembly pose took 650 N
on a finger and the arm, knocked aside, toppled the base). :func:`depth_obstacles` turns the
capture's depth into boxes, in three steps:

1. **The local ground.** The large surfaces among the depth points within ``reach`` of each
   estimated block: up to ``surfaces`` planes found one after another (RANSAC, then least
   squares), each holding at least ``min_surface`` of the points (more than the tops of a few
   blocks) and within ``max_tilt_deg`` of the plane the block stands on. A point's height is its
   height above the lowest of them there: the ground is the upper envelope of the surfaces
   (the support, and the floor beyond its edge or where a sloping support meets it), and what
   stands on any of them is an obstacle. Not the image's dominant plane alone: an eye-in-hand
   view often sees more of the floor than of the support; and not the block's own plane, whose
   tilt a degree or two off (a block settled against another) lifts the table ``reach`` away
   above ``min_height``. The block's own plane is added when no surface passes under it.
2. **What stands on it.** Flying pixels are dropped first (:func:`flying_pixels`: on a depth
   discontinuity of more than ``edge_jump``, on neither side of it): they lie anywhere along the
   ray between the near and the far surface, and would join a block to its neighbour.
   Then the points more than ``min_height`` and less than ``max_height`` above
   the ground around their nearest block (the blocks are at most 80 mm tall; higher is the arm itself),
   outside the estimated target and base grown by ``exclude_margin``.
3. **Boxes.** The points binned on a ``cell``-sized grid over the plane; each 8-connected group
   of occupied cells is one box: the smallest rectangle holding the group's points on the
   plane, grown by ``pad``, from the plane up to its highest point (a high percentile, so that
   a few flying pixels do not raise it). Boxes are conservative (a cylinder becomes its
   bounding box; two blocks touching, one box round both), which is what an obstacle should be.

Metres, world frame. No depth, no obstacles: the planner then models the target and base only.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cell.plugins.motion.pinocchio.shapes import Box, Plane


@dataclass(frozen=True)
class ObstacleConfig:
    """Settings of :func:`depth_obstacles` (m, counts, percent, degrees)."""

    min_height: float = 0.008
    max_height: float = 0.12
    cell: float = 0.005
    min_points: int = 3
    min_cells: int = 4
    exclude_margin: float = 0.008
    reach: float = 0.20
    fit_threshold: float = 0.003
    surfaces: int = 3
    min_surface: float = 0.10
    min_support: int = 300
    max_tilt_deg: float = 20.0
    anchor_tolerance: float = 0.005
    hypotheses: int = 150
    fit_points: int = 4000
    top_percentile: float = 97.0
    pad: float = 0.002
    stride: int = 2
    edge_jump: float = 0.01
    min_range: float = 0.15


def flying_pixels(depth: np.ndarray, jump: float) -> np.ndarray:
    """Pixels (H×W bool) on a depth discontinuity (their 3×3 neighbourhood spans more than
    ``jump`` m) whose depth lies on neither side of it (more than ``jump``/2 from both the
    nearest and the farthest neighbour): a stereo camera's flying pixels, anywhere along the
    ray between the near and the far surface (a 50 mm peg seen 30° off vertical smears them
    30 mm over the table). The surfaces' own edge pixels stay. Missing pixels (0) take no part."""
    z = np.asarray(depth, np.float32)
    has = np.isfinite(z) & (z > 0)
    k = np.ones((3, 3), np.uint8)
    hi = cv2.dilate(np.where(has, z, 0.0).astype(np.float32), k)
    lo = cv2.erode(np.where(has, z, np.float32(1e6)).astype(np.float32), k)
    return has & (hi - lo > jump) & (np.minimum(z - lo, hi - z) > 0.5 * jump)


def local_ground(W: np.ndarray, prior: Plane, config: ObstacleConfig | None = None) -> list[Plane]:
    """The surfaces around a block standing on ``prior`` (its bottom face's plane, through the
    bottom's centre ``prior.point``), among the world points ``W`` (N×3 m): the support it stands
    on first, then any other large surface; see the module's step 1. Never empty."""
    from cell.core.depth.plane import fit_plane

    cfg = config or ObstacleConfig()
    n0, p0 = np.asarray(prior.normal, float), np.asarray(prior.point, float)
    need = max(int(cfg.min_surface * len(W)), cfg.min_support)
    planes: list[Plane] = []
    rest = np.asarray(W, float)
    rng = np.random.default_rng(0)
    for k in range(cfg.surfaces):
        sample = rest if len(rest) <= cfg.fit_points else rest[rng.choice(len(rest), cfg.fit_points, replace=False)]
        fit = fit_plane(sample, threshold=cfg.fit_threshold, iterations=cfg.hypotheses,
                        min_inliers=int(np.ceil(need * len(sample) / max(len(rest), 1))), min_ratio=0.0, seed=k)
        if fit is None:
            break
        n, d = (fit.n, fit.d) if fit.n @ n0 > 0 else (-fit.n, -fit.d)
        plane = Plane(point=n * d, normal=n)
        rest = rest[np.abs(plane.height(rest)) >= cfg.fit_threshold]
        if n @ n0 >= np.cos(np.radians(cfg.max_tilt_deg)):
            planes.append(plane)
    planes.sort(key=lambda g: abs(g.height(p0[None])[0]))
    if not planes or abs(planes[0].height(p0[None])[0]) > cfg.anchor_tolerance:
        planes.insert(0, prior)
    return planes


def depth_obstacles(depth: np.ndarray | None, K: np.ndarray, T_world_cam: np.ndarray, known: list[Box],
                    supports: list[tuple[np.ndarray, Plane]], config: ObstacleConfig | None = None) -> list[Box]:
    """Boxes (world) of what stands on the table in the depth image (H×W m along the optical
    axis, 0 = no measurement; None: no depth, no obstacles) and is not one of the ``known``
    boxes (the estimated blocks). ``supports``: for each estimated block, its centre (3,) and
    the plane it stands on (world, through its bottom face); only points within ``reach`` of a
    centre count, measured against the support fitted around the nearest block
    (:func:`local_ground`)."""
    cfg = config or ObstacleConfig()
    if depth is None or not supports:
        return []
    T = np.asarray(T_world_cam, float)
    z = np.asarray(depth, np.float64)
    z = np.where(flying_pixels(z, cfg.edge_jump), 0.0, z)[:: cfg.stride, :: cfg.stride]
    vv, uu = np.mgrid[0:z.shape[0], 0:z.shape[1]]
    u, v = uu * cfg.stride + 0.5 * cfg.stride, vv * cfg.stride + 0.5 * cfg.stride
    ok = np.isfinite(z) & (z > cfg.min_range)
    if not ok.any():
        return []
    z, u, v = z[ok], u[ok], v[ok]
    P = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    W = P @ T[:3, :3].T + T[:3, 3]
    dist = np.stack([np.linalg.norm((W - c)[:, :2], axis=1) for c, _ in supports], axis=1)
    nearest = np.argmin(dist, axis=1)
    within = dist[np.arange(len(W)), nearest] < cfg.reach
    W, nearest = W[within], nearest[within]
    outside = np.ones(len(W), bool)
    for b in known:  # inside a known block (grown by the margin): neither table nor obstacle
        L = (W - b.T[:3, 3]) @ b.T[:3, :3]
        outside &= ~np.all(np.abs(L) <= np.asarray(b.half) + cfg.exclude_margin, axis=1)
    W, nearest = W[outside], nearest[outside]
    if len(W) < cfg.min_points:
        return []
    h = np.empty(len(W))
    planes = []
    for k, (_, prior) in enumerate(supports):
        sel = nearest == k
        ground = local_ground(W[sel], prior, cfg)
        planes.append(ground[0])
        h[sel] = np.min([g.height(W[sel]) for g in ground], axis=0)
    keep = (h > cfg.min_height) & (h < cfg.max_height)
    W, h, nearest = W[keep], h[keep], nearest[keep]
    if len(W) < cfg.min_points:
        return []
    n = np.asarray(planes[0].normal, float)
    origin = np.asarray(planes[0].point, float)
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    a, b_ = (W - origin) @ e1, (W - origin) @ e2
    ia, ib = np.floor(a / cfg.cell).astype(int), np.floor(b_ / cfg.cell).astype(int)
    ia0, ib0 = ia.min(), ib.min()
    grid = np.zeros((ia.max() - ia0 + 1, ib.max() - ib0 + 1), np.int32)
    np.add.at(grid, (ia - ia0, ib - ib0), 1)
    from scipy.ndimage import label

    labels, count = label(grid >= cfg.min_points, structure=np.ones((3, 3), int))
    cell_label = labels[ia - ia0, ib - ib0]
    out: list[Box] = []
    for k in range(1, count + 1):
        if int((labels == k).sum()) < cfg.min_cells:
            continue
        sel = cell_label == k
        support = planes[int(np.bincount(nearest[sel]).argmax())]
        (ca, cb), (wa, wb), ang = cv2.minAreaRect(np.stack([a[sel], b_[sel]], 1).astype(np.float32))
        th = np.radians(ang)
        ax1, ax2 = e1 * np.cos(th) + e2 * np.sin(th), -e1 * np.sin(th) + e2 * np.cos(th)
        top = float(np.percentile(h[sel], cfg.top_percentile))
        centre = origin + e1 * ca + e2 * cb
        centre = centre - n * float(support.height(centre))  # on the group's own support
        Tb = np.eye(4)
        Tb[:3, 0], Tb[:3, 1], Tb[:3, 2] = ax1, ax2, n
        Tb[:3, 3] = centre + n * top / 2
        half = [wa / 2 + cfg.pad, wb / 2 + cfg.pad, top / 2]
        out.append(Box(Tb, np.array(half), f"seen[{len(out)}]"))
    return out

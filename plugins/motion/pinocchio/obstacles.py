"""Everything else on the table, from the depth image: the obstacles the planner avoids besides
the target and the base.

The pose stage estimates two blocks; a scene has more, and a finger descending beside the base
can land on a third block standing there (measured: a peg 40 mm from the assembly pose took 650 N
on a finger and the arm, knocked aside, toppled the base). :func:`depth_obstacles` turns the
capture's depth into boxes: the pixels standing more than ``min_height`` above the support plane
(world frame), minus those inside the estimated target and base (grown by ``exclude_margin``),
and below ``max_height`` (the blocks are at most 80 mm tall; higher is the arm itself), binned on a ``cell``-sized grid over the plane; each 8-connected group of occupied cells is one
box, the group's footprint on the plane and from the plane up to its highest point (a high
percentile, so that a few flying pixels do not raise it). Boxes are conservative (a cylinder
becomes its bounding box), which is what an obstacle should be. Only what is within ``reach``
of the base or the target is kept. Metres, world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.plugins.motion.pinocchio.shapes import Box, Plane


@dataclass(frozen=True)
class ObstacleConfig:
    """Settings of :func:`depth_obstacles` (m, counts, percent)."""

    min_height: float = 0.008
    cell: float = 0.005
    min_points: int = 3
    min_cells: int = 4
    exclude_margin: float = 0.008
    reach: float = 0.20
    top_percentile: float = 97.0
    stride: int = 2
    min_range: float = 0.15
    max_height: float = 0.12


def depth_obstacles(depth: np.ndarray | None, K: np.ndarray, T_world_cam: np.ndarray, known: list[Box],
                    centres: list[np.ndarray], config: ObstacleConfig | None = None) -> list[Box]:
    """Boxes (world) of what stands on the table in the depth image (H×W m, 0 = no measurement;
    None: no depth, no obstacles) and is not one of the ``known`` boxes (the estimated blocks),
    within ``reach`` of one of ``centres`` (3,) m. The table is the depth image's dominant plane
    (:func:`cell.core.depth.proposals.table_plane`), not a plane derived from the estimated
    blocks, whose tilt a few degrees off would lift the far table above ``min_height``."""
    from cell.core.depth.proposals import table_plane

    cfg = config or ObstacleConfig()
    if depth is None:
        return []
    cam_plane = table_plane(depth, K)
    if cam_plane is None:
        return []
    R, t = np.asarray(T_world_cam, float)[:3, :3], np.asarray(T_world_cam, float)[:3, 3]
    n_w = R @ cam_plane.n
    n_w = n_w if n_w[2] > 0 else -n_w  # up
    plane = Plane(point=R @ (cam_plane.n * cam_plane.d) + t, normal=n_w)
    z = np.asarray(depth, np.float64)[:: cfg.stride, :: cfg.stride]
    vv, uu = np.mgrid[0:z.shape[0], 0:z.shape[1]]
    u, v = uu * cfg.stride + 0.5 * cfg.stride, vv * cfg.stride + 0.5 * cfg.stride
    ok = np.isfinite(z) & (z > cfg.min_range)
    if not ok.any():
        return []
    z, u, v = z[ok], u[ok], v[ok]
    P = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    W = P @ np.asarray(T_world_cam, float)[:3, :3].T + np.asarray(T_world_cam, float)[:3, 3]
    h = plane.height(W)
    keep = (h > cfg.min_height) & (h < cfg.max_height)
    W, h = W[keep], h[keep]
    if centres:
        d = np.min([np.linalg.norm((W - c)[:, :2], axis=1) for c in centres], axis=0)
        W, h = W[d < cfg.reach], h[d < cfg.reach]
    for b in known:  # inside a known block (grown by the margin): not an obstacle
        L = (W - b.T[:3, 3]) @ b.T[:3, :3]
        inside = np.all(np.abs(L) <= np.asarray(b.half) + cfg.exclude_margin, axis=1)
        W, h = W[~inside], h[~inside]
    if len(W) < cfg.min_points:
        return []
    n = np.asarray(plane.normal, float)
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    a, b_ = (W - plane.point) @ e1, (W - plane.point) @ e2
    ia, ib = np.floor(a / cfg.cell).astype(int), np.floor(b_ / cfg.cell).astype(int)
    ia0, ib0 = ia.min(), ib.min()
    grid = np.zeros((ia.max() - ia0 + 1, ib.max() - ib0 + 1), np.int32)
    np.add.at(grid, (ia - ia0, ib - ib0), 1)
    from scipy.ndimage import label

    occupied = grid >= cfg.min_points
    labels, count = label(occupied, structure=np.ones((3, 3), int))
    cell_label = labels[ia - ia0, ib - ib0]
    out: list[Box] = []
    for k in range(1, count + 1):
        if int((labels == k).sum()) < cfg.min_cells:
            continue
        sel = cell_label == k
        lo_a, hi_a = (ia[sel].min()) * cfg.cell, (ia[sel].max() + 1) * cfg.cell
        lo_b, hi_b = (ib[sel].min()) * cfg.cell, (ib[sel].max() + 1) * cfg.cell
        top = float(np.percentile(h[sel], cfg.top_percentile))
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = e1, e2, n
        T[:3, 3] = plane.point + e1 * (lo_a + hi_a) / 2 + e2 * (lo_b + hi_b) / 2 + n * top / 2
        out.append(Box(T, np.array([(hi_a - lo_a) / 2, (hi_b - lo_b) / 2, top / 2]), f"seen[{len(out)}]"))
    return out

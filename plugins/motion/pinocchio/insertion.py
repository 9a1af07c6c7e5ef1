"""The guarded insertion of a sinking fit (insert, combine) and its search alternatives.

The block ends a clearance of 1 mm a side inside the base; a pose estimated a millimetre or two
off, or turned a few degrees, puts its bottom on the rim. The plan therefore stops the final
approach a little above the rim and inserts as a guarded move (:class:`cell.core.data.ContactGuard`):
a driver that senses contact stops on the rim, backs out and tries the alternatives, each the
same insertion with the block shifted across the fit and/or turned about the insertion axis
(a search like the spiral searches of force-controlled peg-in-hole), ordered by how far they
are from the estimate. Frames: world = robot base; metres, radians.
"""

from __future__ import annotations

import numpy as np

from cell.core.blocks.catalog import BlockSpec
from cell.core.data import JointTrajectory
from cell.plugins.motion.pinocchio.model import RobotModel


def search_offsets(target: BlockSpec, tries: int, step: float, turn_deg: float) -> list[tuple[float, float, float]]:
    """Up to ``tries`` (shift along axis 1 m, shift along axis 2 m, turn rad) offsets of the
    inserted block, nearest first. A round block (a peg in a hole; the fit forgives about the
    clearance in every direction) is shifted to the points of a hexagonal lattice 1.5 ``step``
    apart, out to 3 ``step``, and never turned. A box (a tongue in a slot open at its ends) is
    shifted across its thinnest horizontal side by 0, ±1 and ±2 ``step`` and turned by 0, ±1 and
    ±2 ``turn_deg``; nearness counts a step and a turn alike."""
    if tries <= 0:
        return []
    s, a = float(step), float(np.deg2rad(turn_deg))
    out: list[tuple[float, float, float, float]] = []
    if target.symmetries.continuous:
        d = 1.5 * s
        for i in range(-3, 4):
            for j in range(-3, 4):
                x, y = d * (i + 0.5 * j), d * (np.sqrt(3.0) / 2.0) * j
                r = float(np.hypot(x, y))
                if 1e-9 < r <= 3.0 * s + 1e-9:
                    out.append((r, float(np.arctan2(y, x) % (2 * np.pi)), float(x), float(y)))
        return [(x, y, 0.0) for _, _, x, y in sorted(out)][:tries]
    for i in (-2, -1, 0, 1, 2):
        for k in (-2, -1, 0, 1, 2):
            if i or k:
                out.append((float(np.hypot(i, k)), float(abs(k)), float(i * s), float(k * a)))
    return [(x, 0.0, t) for _, _, x, t in sorted(out, key=lambda o: (o[0], o[1], -o[2], -o[3]))][:tries]


def search_axes(target: BlockSpec, T_world_assembly: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two horizontal unit axes (world) the search shifts along: the block's thinnest
    horizontal side first (x or y of its assembly pose), made perpendicular to ``up``."""
    h = target.half_extents
    thin = 0 if h[0] <= h[1] else 1
    e1 = np.asarray(T_world_assembly[:3, thin], float)
    e1 = e1 - (e1 @ up) * up
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(up, e1)


def moved(T: np.ndarray, centre: np.ndarray, shift: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """``T`` turned by ``angle`` rad about the line through ``centre`` along unit ``axis``, then
    moved by ``shift`` (m), all in the world frame."""
    k = np.asarray(axis, float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    M = np.array(T, dtype=np.float64)
    M[:3, :3] = R @ M[:3, :3]
    M[:3, 3] = R @ (M[:3, 3] - centre) + centre + shift
    return M


def arrival_time(trajectory: JointTrajectory, robot: RobotModel, tolerance: float) -> float:
    """The earliest time (s) from which the TCP stays within ``tolerance`` (m) of where the
    trajectory ends."""
    end = robot.fk(trajectory.q[-1])[:3, 3]
    far = [float(np.linalg.norm(robot.fk(q)[:3, 3] - end)) > tolerance for q in trajectory.q]
    last_far = max((i for i, f in enumerate(far) if f), default=-1)
    return float(trajectory.t[min(last_far + 1, len(far) - 1)])

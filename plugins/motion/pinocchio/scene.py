"""What the planner knows about the scene, built only from the request: block types (from the
grounded phrases, else measured from the depth image), canonical block poses, the support
plane, the assembly pose and the direction of the final approach.

Frames: world = robot base (m). A block's canonical pose is the representative (under the
block's symmetries) whose +z is closest to world up; its bottom face lies on the support plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import structlog

from cell.core.assembly.catalog import SIDE_ACTIONS, why_invalid
from cell.core.blocks.catalog import BlockSpec, get_block
from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.data import GraspRequest, Observation
from cell.core.errors import NoGraspFound
from cell.plugins.motion.pinocchio.collision import Plane

log = structlog.get_logger(__name__)

UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class SceneEstimate:
    """The planner's view of one task (world frame, metres).

    ``T_world_target`` / ``T_world_base``: canonical poses; ``T_world_target_est``: the pose as
    estimated (the frame ``Grasp.T_target_tcp`` refers to); ``T_world_assembly``: where the
    target's frame goes; ``plane``: the support plane under the base (its bottom face);
    ``plane_target``: the plane under the target (its bottom face);
    ``approach``: unit direction of the final approach (down for stack / insert / combine,
    horizontal toward the base for side actions); ``up``: the plane normal.
    """

    action: str
    target: BlockSpec
    base: BlockSpec
    T_world_target_est: np.ndarray
    T_world_target: np.ndarray
    T_world_base: np.ndarray
    T_world_assembly: np.ndarray
    plane: Plane
    plane_target: Plane
    approach: np.ndarray
    up: np.ndarray
    type_source: dict[str, str]

    @property
    def side(self) -> bool:
        """True for the side actions (front, back, left, right)."""
        return self.action in SIDE_ACTIONS


def canonical_pose(spec: BlockSpec, T_world_block: np.ndarray, up: np.ndarray = UP) -> np.ndarray:
    """``T_world_block · S`` for the symmetry S (identity included) whose +z is closest to ``up``."""
    best, best_s = T_world_block, float(T_world_block[:3, 2] @ up)
    for S in spec.symmetries.discrete:
        T = T_world_block @ S
        s = float(T[:3, 2] @ up)
        if s > best_s + 1e-9:
            best, best_s = T, s
    return np.array(best)


def type_from_phrase(phrase: str) -> str | None:
    """The block type a grounded phrase names ("the red peg …" → ``peg``), or None when it
    uses a generic noun or cannot be parsed."""
    from cell.core.language.parsing import parse_expression

    try:
        return parse_expression(phrase).type if phrase else None
    except Exception:  # noqa: BLE001 - free text the rule parser does not know
        return None


def _block_points(obs: Observation, box: np.ndarray, T_world_block: np.ndarray, stride: int = 2) -> np.ndarray | None:
    """Depth pixels inside ``box`` (xyxy px) as points (N×3, m) in the block frame."""
    if obs.depth is None:
        return None
    K = obs.camera.intrinsics
    x1, y1, x2, y2 = (int(np.floor(box[0])), int(np.floor(box[1])), int(np.ceil(box[2])), int(np.ceil(box[3])))
    d = np.asarray(obs.depth)[y1:y2:stride, x1:x2:stride]
    vv, uu = np.mgrid[y1:y2:stride, x1:x2:stride]
    ok = np.isfinite(d) & (d > 0.05)
    z = d[ok]
    if z.size < 20:
        return None
    pc = np.stack([(uu[ok] + 0.5 - K.cx) / K.fx * z, (vv[ok] + 0.5 - K.cy) / K.fy * z, z], axis=1)
    T = np.linalg.inv(T_world_block) @ obs.camera.T_world_cam
    return pc @ T[:3, :3].T + T[:3, 3]


def measure_type(obs: Observation, box: np.ndarray, T_world_block_est: np.ndarray,
                 candidates: list[str]) -> str | None:
    """The candidate type whose shape best explains the depth pixels in ``box`` around the
    estimated pose (height from the top face — the frame origin is the box centre —, footprint
    extents, and empty corners for round blocks). None without usable depth."""
    best, best_err = None, np.inf
    for t in candidates:
        spec = get_block(t)
        T = canonical_pose(spec, T_world_block_est)
        P = _block_points(obs, box, T)
        if P is None:
            return None
        h = spec.half_extents
        win = np.abs(P[:, 0]) < h[0] + 0.006
        win &= np.abs(P[:, 1]) < h[1] + 0.006
        win &= P[:, 2] > -h[2] + 0.004
        Q = P[win]
        if Q.shape[0] < 15:
            continue
        top = float(np.percentile(Q[:, 2], 97))
        ex = float(np.percentile(np.abs(Q[:, 0]), 97))
        ey = float(np.percentile(np.abs(Q[:, 1]), 97))
        err = abs(top - h[2]) + abs(ex - h[0]) + abs(ey - h[1])
        # footprint occupancy: points well above the plane outside the candidate's box
        out = (np.abs(P[:, 0]) > h[0] + 0.003) | (np.abs(P[:, 1]) > h[1] + 0.003)
        out &= (P[:, 2] > -h[2] + 0.006) & (np.abs(P[:, 0]) < 0.05) & (np.abs(P[:, 1]) < 0.05)
        err += 0.05 * float(np.mean(out)) if P.shape[0] else 0.0
        round_ = bool(spec.symmetries.continuous)
        corner = (np.abs(Q[:, 0]) > 0.8 * h[0]) & (np.abs(Q[:, 1]) > 0.8 * h[1]) & (Q[:, 2] > 0.0)
        frac = float(np.mean(corner))
        err += 0.01 * frac / 0.1 if round_ else 0.01 * max(0.0, 0.05 - frac) / 0.05
        log.debug("type fit", type=t, err=round(err, 5))
        if err < best_err:
            best, best_err = t, err
    return best


def resolve_types(request: GraspRequest, world: dict[str, np.ndarray]) -> tuple[str, str, dict[str, str]]:
    """(target type, base type, how each was found). Phrases first; depth measurement for a
    generic phrase; the action restricts the candidates to valid assemblies."""
    g = request.grounding
    action = g.action
    src: dict[str, str] = {}
    types: dict[str, str | None] = {}
    for role in ("target", "base"):
        t = type_from_phrase(getattr(g, role).phrase)
        types[role] = t
        if t is not None:
            src[role] = "phrase"
    for role in ("target", "base"):
        if types[role] is not None:
            continue
        other = "base" if role == "target" else "target"
        cands = list(BLOCK_TYPES)
        if action is not None and types[other] is not None:
            if role == "target":
                cands = [c for c in cands if why_invalid(str(types[other]), c, action) is None]
            else:
                cands = [c for c in cands if why_invalid(c, str(types[other]), action) is None]
            cands = cands or list(BLOCK_TYPES)
        t = measure_type(request.observation, getattr(g, role).box_xyxy, world[f"T_world_{role}"], cands)
        if t is None:
            raise NoGraspFound(f"the {role} block's type is not named by the phrase "
                               f"{getattr(g, role).phrase!r} and could not be measured from depth")
        types[role] = t
        src[role] = "depth"
    return str(types["target"]), str(types["base"]), src


def estimate_scene(request: GraspRequest) -> SceneEstimate:
    """Build the :class:`SceneEstimate` of a grasp request (raises :class:`NoGraspFound` when
    the action or block types cannot be established)."""
    world = request.world_poses
    action = request.grounding.action
    if action is None:
        raise NoGraspFound("the grounding gave no assembly action; the planner needs one")
    tt, bt, src = resolve_types(request, world)
    target, base = get_block(tt), get_block(bt)
    T_b = canonical_pose(base, world["T_world_base"])
    T_t = canonical_pose(target, world["T_world_target"])
    up = T_b[:3, 2] / np.linalg.norm(T_b[:3, 2])
    plane = Plane(point=T_b[:3, 3] - up * base.half_extents[2], normal=up)
    up_t = T_t[:3, 2] / np.linalg.norm(T_t[:3, 2])
    plane_t = Plane(point=T_t[:3, 3] - up_t * target.half_extents[2], normal=up_t)
    T_a = world["T_world_assembly"]
    if action in SIDE_ACTIONS:
        d = T_b[:3, 3] - T_a[:3, 3]
        d = d - (d @ up) * up
        n = np.linalg.norm(d)
        approach = d / n if n > 1e-6 else -T_b[:3, 0]
    else:
        approach = -up
    log.debug("scene estimate", target=tt, base=bt, action=action, sources=src)
    return SceneEstimate(action=action, target=target, base=base, T_world_target_est=np.array(world["T_world_target"]),
                         T_world_target=T_t, T_world_base=T_b, T_world_assembly=np.array(T_a), plane=plane, plane_target=plane_t,
                         approach=approach, up=up, type_source=src)

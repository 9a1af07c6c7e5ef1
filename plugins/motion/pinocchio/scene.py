"""What the planner knows about the scene, built only from the request: block types (from the
grounded phrases, else measured from the depth image), canonical block poses, the support
plane, the assembly pose and the direction of the final approach.

The grasp and the motion stage both ask for the estimate of the same request; it is built once
and handed to both (the last request's estimate is kept while that request object lives and
its depth image is the same array).

Frames: world = robot base (m). A block's canonical pose is the representative (under the
block's symmetries) whose +z is closest to world up; its bottom face lies on the support plane.
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass

import numpy as np
import structlog

from cell.core.assembly.catalog import SIDE_ACTIONS, why_invalid
from cell.core.blocks.catalog import BlockSpec, get_block
from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.data import GraspRequest
from cell.core.errors import NoGraspFound
from cell.core.blocks.identify import canonical_pose, measure_type, type_from_phrase
from cell.plugins.motion.pinocchio.obstacles import depth_obstacles
from cell.plugins.motion.pinocchio.shapes import Box, Plane, block_boxes

log = structlog.get_logger(__name__)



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
    obstacles: tuple[Box, ...] = ()
    """What else stands on the table near the task, from the depth image (:mod:`.obstacles`)."""

    @property
    def side(self) -> bool:
        """True for the side actions (front, back, left, right)."""
        return self.action in SIDE_ACTIONS


def resolve_types(request: GraspRequest, world: dict[str, np.ndarray]) -> tuple[str, str, dict[str, str]]:
    """(target type, base type, how each was found). The type the grounding read from the whole
    instruction (``GroundedPhrase.block_type``: "the hole of the purple box" names a block with a
    hole, though "box" alone is a cube's noun) first, as the pose stage takes it; then the phrase's
    own noun; then the types the pose stage reported (``PoseResult.target_type`` / ``base_type``);
    depth measurement for the rest, the action restricting the candidates to valid assemblies."""
    g = request.grounding
    action = g.action
    src: dict[str, str] = {}
    types: dict[str, str | None] = {}
    for role in ("target", "base"):
        phrase = getattr(g, role)
        found: list[tuple[str, str | None]] = [("grounding", phrase.block_type),
                                               ("phrase", type_from_phrase(phrase.phrase)),
                                               ("pose", getattr(request.poses, f"{role}_type"))]
        types[role] = None
        for source, t in found:
            if t is not None:
                types[role], src[role] = t, source
                break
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
        obs = request.observation
        t = measure_type(obs.depth, obs.camera.intrinsics.K, obs.camera.T_world_cam, getattr(g, role).box_xyxy,
                         world[f"T_world_{role}"], cands)
        if t is None:
            raise NoGraspFound(f"the {role} block's type is not named by the phrase "
                               f"{getattr(g, role).phrase!r} and could not be measured from depth")
        types[role] = t
        src[role] = "depth"
    return str(types["target"]), str(types["base"]), src


_LAST: list = []  # [(weak reference to the request, its depth array, its estimate)]
_LAST_LOCK = threading.Lock()


def estimate_scene(request: GraspRequest) -> SceneEstimate:
    """The :class:`SceneEstimate` of a grasp request (raises :class:`NoGraspFound` when the
    action or block types cannot be established); the same request object asked again gets the
    estimate already built (see the module docstring)."""
    with _LAST_LOCK:
        if _LAST:
            ref, depth, scene = _LAST[0]
            if ref() is request and depth is request.observation.depth:
                return scene
    scene = build_scene(request)
    with _LAST_LOCK:
        _LAST[:] = [(weakref.ref(request), request.observation.depth, scene)]
    return scene


def build_scene(request: GraspRequest) -> SceneEstimate:
    """Build the :class:`SceneEstimate` of a grasp request (no reuse; see :func:`estimate_scene`)."""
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
    obs = request.observation
    obstacles = depth_obstacles(obs.depth, obs.camera.intrinsics.K, obs.camera.T_world_cam,
                                block_boxes(base, T_b, "base") + block_boxes(target, T_t, "target"),
                                [(T_b[:3, 3], plane), (T_t[:3, 3], plane_t)])
    log.debug("scene estimate", target=tt, base=bt, action=action, sources=src, obstacles=len(obstacles))
    return SceneEstimate(action=action, target=target, base=base, T_world_target_est=np.array(world["T_world_target"]),
                         T_world_target=T_t, T_world_base=T_b, T_world_assembly=np.array(T_a), plane=plane, plane_target=plane_t,
                         approach=approach, up=up, type_source=src, obstacles=tuple(obstacles))

"""Parallel-jaw grasp planning from block geometry.

Candidates (in the target's canonical frame, z up): **top-down** grasps (tool z = −z_block)
closing along the block's x or y axis (every 30° for round blocks), both wrist signs; and
**side** grasps (tool z horizontal along ±x / ±y, camera up) for blocks tall enough for the
gripper body to clear the plane. Each is filtered by the stroke, pad contact (the pads must
touch a face that spans the block), table clearance (finger tips above the support plane, and
above the base's top for insert / combine), collisions of the gripper with the support plane
and the base, and IK feasibility at the grasp **and** at the place pose
``T_world_assembly · S · T_target_tcp`` for the target's symmetries S. Survivors are ranked by
distance from the joint limits and manipulability.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import structlog

from cell.core.data import Grasp
from cell.core.errors import IKInfeasible, NoGraspFound
from cell.core.geometry import invert, make_transform
from cell.core.robot import gripper as g
from cell.plugins.motion.pinocchio.collision import CollisionChecker
from cell.plugins.motion.pinocchio.shapes import block_boxes, box_plane_distance, signed_distance
from cell.plugins.motion.pinocchio.config import PinocchioConfig
from cell.plugins.motion.pinocchio.ik import IKSolver
from cell.plugins.motion.pinocchio.model import RobotModel
from cell.plugins.motion.pinocchio.scene import SceneEstimate

log = structlog.get_logger(__name__)

PAD_HALF_LEN = g.PAD_SIZE[2] / 2.0
PAD_HALF_WIDTH = g.PAD_SIZE[0] / 2.0
BODY_HALF_X = g.BODY_SIZE[0] / 2.0


@dataclass(frozen=True)
class Candidate:
    """A grasp in the target's canonical frame: ``T_block_tcp`` (4×4, m), ``extent`` — the
    block's width between the pads (m), ``kind`` — ``top`` or ``side``."""

    kind: str
    T_block_tcp: np.ndarray
    extent: float
    tilt: float = 0.0
    """Rotation (rad) of a top grasp about its closing axis away from straight down."""
    shift: float = 0.0
    """Offset (m) of the pads' centre from the block's centre along the pads' width (the TCP
    x axis) in a top grasp; non-zero where the pads are wider than the face they hold (or than
    a peg's diameter), so that one pad edge is flush with a side of the block and nothing
    overhangs there: the side a side action puts against the base."""


@dataclass(frozen=True)
class PlannedGrasp:
    """A feasible grasp with its IK solutions (rad): at the grasp and at the place pose."""

    grasp: Grasp
    q_grasp: np.ndarray
    q_place: np.ndarray
    kind: str
    score: float


def _frame(x: np.ndarray, y: np.ndarray, z: np.ndarray, p: np.ndarray) -> np.ndarray:
    return make_transform(np.column_stack([x, y, z]), p)


def _contact_ok(scene: SceneEstimate, axis: int, z_lo: float, z_hi: float, min_contact: float) -> bool:
    """Both pads (closing along block ``axis`` 0/1, pad spanning block z in [z_lo, z_hi] and
    ±half pad width along the other horizontal axis) touch a primitive reaching the face."""
    spec = scene.target
    other = 1 - axis
    ext = spec.half_extents[axis]
    for sign in (1.0, -1.0):
        ok = False
        for prim in spec.primitives:
            c = prim.T_block_prim[:3, 3]
            half = np.asarray(prim.size) / 2.0 if hasattr(prim, "size") else np.array([prim.radius, prim.radius, prim.height / 2])
            if sign * c[axis] + half[axis] < ext - 1e-3:
                continue
            dz = min(z_hi, c[2] + half[2]) - max(z_lo, c[2] - half[2])
            db = min(PAD_HALF_WIDTH, c[other] + half[other]) - max(-PAD_HALF_WIDTH, c[other] - half[other])
            if dz >= min_contact and db >= 0.006:
                ok = True
                break
        if not ok:
            return False
    return True


def sink_depth(scene: SceneEstimate) -> float:
    """How far (m) the target's bottom ends below the base's top at the assembly pose (> 0 for
    insert / combine, 0 otherwise)."""
    if scene.side:
        return 0.0
    T_ba = invert(scene.T_world_base) @ scene.T_world_assembly
    bottom = T_ba[2, 3] - scene.target.half_extents[2]
    return max(0.0, float(scene.base.half_extents[2] - bottom))


def candidates(scene: SceneEstimate, cfg: PinocchioConfig) -> tuple[list[Candidate], list[str]]:
    """All geometric candidates for the scene's target and the reasons others were dropped."""
    spec = scene.target
    h = spec.half_extents
    H = 2.0 * h[2]
    round_ = bool(spec.symmetries.continuous)
    out: list[Candidate] = []
    why: list[str] = []
    ez = np.array([0.0, 0.0, 1.0])
    # top-down: the deepest grasp, and for side actions one whose finger tips clear the base
    lift = max(PAD_HALF_LEN + cfg.tip_clearance, sink_depth(scene) + PAD_HALF_LEN + cfg.tip_clearance)
    heights = [-h[2] + lift]
    if scene.side:
        base_top = 2.0 * scene.base.half_extents[2]  # above the shared support plane
        z_hi = -h[2] + base_top + 0.0035 + PAD_HALF_LEN
        if z_hi > heights[0] + 1e-3 and h[2] - (z_hi - PAD_HALF_LEN) >= 0.0059:
            heights.append(z_hi)
    if min(heights[0] + PAD_HALF_LEN, h[2]) - (heights[0] - PAD_HALF_LEN) < cfg.min_contact:
        why.append(f"top-down: the {spec.type} is too short for the pads above the "
                   f"{'base top' if sink_depth(scene) > 0 else 'support plane'}")
        heights = []
    dirs: list[tuple[np.ndarray, float, int | None]] = []
    if round_:
        for k in range(6):
            ang = np.pi * k / 6
            dirs.append((np.array([np.cos(ang), np.sin(ang), 0.0]), 2.0 * h[0], None))
    else:
        dirs += [(np.array([1.0, 0.0, 0.0]), 2.0 * h[0], 0), (np.array([0.0, 1.0, 0.0]), 2.0 * h[1], 1)]
    for hi, z_tcp in enumerate(heights):
        mc = cfg.min_contact if hi == 0 else 0.0059
        for a, e, axis in dirs:
            if e + cfg.open_margin > g.STROKE:
                why.append(f"top-down across {e * 1000:.0f} mm: wider than the {g.STROKE * 1000:.0f} mm stroke")
                continue
            if axis is not None and not _contact_ok(scene, axis, z_tcp - PAD_HALF_LEN, z_tcp + PAD_HALF_LEN, mc):
                why.append(f"top-down across axis {'xy'[axis]}: pads would not touch a full face")
                continue
            # pads wider than the face they hold overhang on both sides; flush with one face,
            # the overhang goes to the other (a thin block placed against the base's side; a
            # peg, whose line of contact may lie anywhere across the flat pads, likewise)
            over = PAD_HALF_WIDTH - (h[1 - axis] if axis is not None else h[0])
            shifts = (over, -over) if over > 1e-3 else ()
            for s in (1.0, -1.0):
                y = s * a
                z = -ez
                x = np.cross(y, z)
                out.append(Candidate("top", _frame(x, y, z, np.array([0.0, 0.0, z_tcp])), e))
                for d in shifts:
                    out.append(Candidate("top", _frame(x, y, z, np.array([0.0, 0.0, z_tcp]) + d * x), e,
                                         shift=float(d)))
                # tilted about the closing axis (the pads stay flat on the same faces): moves
                # the wrist in or out for poses at the edge of the reach (elbow at its limit)
                for tilt in TILTS:
                    zt = np.cos(tilt) * z + np.sin(tilt) * x
                    out.append(Candidate("top", _frame(np.cross(y, zt), y, zt, np.array([0.0, 0.0, z_tcp])), e,
                                         tilt=float(tilt)))
    # side
    if cfg.side_grasps:
        h_tcp = BODY_HALF_X + cfg.tip_clearance
        z_c = -h[2] + h_tcp
        if min(z_c + PAD_HALF_WIDTH, h[2]) - (z_c - PAD_HALF_WIDTH) >= cfg.min_contact and H > h_tcp:
            for u, axis in ((np.array([1.0, 0, 0]), 1), (np.array([-1.0, 0, 0]), 1), (np.array([0, 1.0, 0]), 0),
                            (np.array([0, -1.0, 0]), 0)):
                e = 2.0 * h[axis]
                if e + cfg.open_margin > g.STROKE:
                    continue
                x = ez
                y = np.cross(u, x)
                out.append(Candidate("side", _frame(x, y, u, np.array([0.0, 0.0, z_c])), e))
    return out, why


SHORT_CONTACT = 0.015
"""Pad contact length along the approach (m) below which a grasp counts as short."""


def pad_contact(scene: SceneEstimate, c: "Candidate") -> float:
    """Length (m) along the tool axis over which the pads touch the block (top grasps: from
    the finger tips up to the block's top; side grasps: the pad width within the block)."""
    h = scene.target.half_extents
    if c.kind == "top":
        z = float(c.T_block_tcp[2, 3])
        return max(0.0, min(z + PAD_HALF_LEN, h[2]) - (z - PAD_HALF_LEN))
    return 2.0 * PAD_HALF_WIDTH


TILTS: tuple[float, ...] = (np.deg2rad(20.0), -np.deg2rad(20.0))
"""Tilts of the top-down grasps about the closing axis, tried after the straight ones."""

STANDOFFS: tuple[float, ...] = (0.0, 0.0015, 0.003, 0.004)
"""Release points short of the assembly pose (m, against the approach) tried when the pads
would touch the base at the exact pose (side actions with pads wider than the block)."""


def place_clearance(chk: CollisionChecker, T_wp: np.ndarray, extent: float, open_width: float,
                    scene: SceneEstimate) -> tuple[str | None, float]:
    """(collision or None, standoff m): the smallest standoff in :data:`STANDOFFS` at which the
    gripper at ``T_wp``, closed on the block (``extent`` m) and opened to release it
    (``open_width`` m), clears the base and the plane."""
    hit = None
    for so in STANDOFFS if scene.side else (0.0,):
        T = T_wp.copy()
        T[:3, 3] -= scene.approach * so
        hit = chk.pose_collision(T, extent, place=True) or chk.pose_collision(T, open_width, place=True)
        if hit is None:
            return None, so
    return hit, 0.0


SIDE_LANES: tuple[float, ...] = (1.0, 0.5)
"""Fractions of ``side_preplace_offset`` tried for the last horizontal slide of a side
placement: the full slide first, a shorter one when what else stands on the table leaves no
room for the block behind its lane (none at all would bring the block down touching the base)."""


def approach_obstructed(chk: CollisionChecker, T_wp: np.ndarray, T_tcp_target: np.ndarray, extent: float,
                        standoff: float, scene: SceneEstimate, cfg: PinocchioConfig,
                        lane: float | None = None) -> str | None:
    """The first thing seen on the table (``scene.obstacles``, not the base) that the hand or the
    held block would hit on the way to the release pose ``T_wp`` — down from the pre-assembly
    height ``lane`` m (default ``side_preplace_offset``) short of it beside the base (side
    actions), or down onto the base — or None. Checked at a few poses along that way, the plan
    checking the whole of it later."""
    if not scene.obstacles:
        return None
    held = block_boxes(scene.target, np.eye(4), "held target")
    T_tcp_held = [T_tcp_target @ b.T for b in held]
    obstacles = list(scene.obstacles)
    T_end = T_wp.copy()
    T_end[:3, 3] -= scene.approach * standoff
    poses = []
    if scene.side:
        T_end[:3, 3] -= scene.approach * (cfg.side_preplace_offset if lane is None else lane)
        for k in np.linspace(0.0, cfg.preplace_offset, 5):
            poses.append(T_end.copy())
            poses[-1][:3, 3] += scene.up * (k + 0.002)
    else:
        for k in np.linspace(0.01, cfg.preplace_offset, 5):
            poses.append(T_end.copy())
            poses[-1][:3, 3] -= scene.approach * k
    for T in poses:
        hit = chk.pose_collision(T, extent, held, T_tcp_held, obstacles=obstacles, held_plane_margin=-0.01)
        if hit:
            return hit
    return None


def clear_lane(chk: CollisionChecker, T_wp: np.ndarray, T_tcp_target: np.ndarray, extent: float,
               standoff: float, scene: SceneEstimate, cfg: PinocchioConfig) -> tuple[str | None, float]:
    """(obstruction or None, lane m): the longest final slide of :data:`SIDE_LANES` whose way
    down is clear of what else is seen (:func:`approach_obstructed`); ``side_preplace_offset``
    for actions that are no side placement, or when nothing else is seen."""
    if not scene.side or not scene.obstacles:
        return approach_obstructed(chk, T_wp, T_tcp_target, extent, standoff, scene, cfg), cfg.side_preplace_offset
    hit = None
    for f in SIDE_LANES:
        lane = f * cfg.side_preplace_offset
        hit = approach_obstructed(chk, T_wp, T_tcp_target, extent, standoff, scene, cfg, lane)
        if hit is None:
            return None, lane
    return hit, cfg.side_preplace_offset


ASSEMBLY_PENETRATION = 0.0015
"""How far (m) the target at its assembly pose may sink into the base or the support plane
before the pose counts as impossible (estimated poses are a millimetre or so off)."""

FIT_AXIS_BONUS = 0.1
"""Score added to a grasp of a sinking fit (insert, combine) that closes across the target's
thinnest horizontal side."""


def fits_across_tight_axis(scene: SceneEstimate, c: "Candidate") -> bool:
    """Whether ``c`` is a top grasp of a box-shaped target sinking into its base (insert,
    combine) that closes across the target's thinnest horizontal side (block x or y). Closing
    there the pads push the block onto the gripper's centre line along that side and turn its
    long faces flat against them: the error of the estimated pose across the side and about
    the vertical (yaw) is taken out before the fit, whose clearance along it is 1 mm a side
    (measured: a tongue closed on its 10 mm ends keeps a 2.9 mm lateral error and jams on the
    slot's rim; closed across its thickness it slides in)."""
    spec = scene.target
    if c.kind != "top" or spec.symmetries.continuous or sink_depth(scene) <= 0.0:
        return False
    h = spec.half_extents
    if abs(h[0] - h[1]) < 1e-4:
        return False
    thin = 0 if h[0] < h[1] else 1
    return bool(abs(c.T_block_tcp[thin, 1]) > 0.9)


class GraspEvaluator:
    """Filters and ranks candidates with IK and collision checks."""

    def __init__(self, robot: RobotModel, ik: IKSolver, cfg: PinocchioConfig) -> None:
        self.robot = robot
        self.ik = ik
        self.cfg = cfg

    def checker(self, scene: SceneEstimate, at_target: bool = False) -> CollisionChecker:
        """Collision checker with the base as obstacle and the support plane under the base
        (``at_target``: under the target)."""
        return CollisionChecker(self.robot, scene.plane_target if at_target else scene.plane,
                                block_boxes(scene.base, scene.T_world_base, "base") + ([] if at_target else list(scene.obstacles)),
                                plane_margin=self.cfg.collision_margin, block_margin=self.cfg.collision_margin)

    def check_assembly_pose(self, scene: SceneEstimate) -> None:
        """Raise :class:`NoGraspFound` when the assembly pose puts the target inside the base or
        below the support plane by more than :data:`ASSEMBLY_PENETRATION` (exact shapes: the
        catalogue's boxes and cylinders, penetration depth from coal)."""
        tb = block_boxes(scene.target, scene.T_world_assembly, "target at assembly")
        chk = self.checker(scene)
        for b in tb:
            below = -box_plane_distance(b, scene.plane)
            if below > ASSEMBLY_PENETRATION:
                raise NoGraspFound(f"the assembly pose is in collision: {b.name} is "
                                   f"{below * 1000:.1f} mm below the support plane")
            for o in chk.obstacles:
                depth = -signed_distance(b, o)
                if depth > ASSEMBLY_PENETRATION:
                    raise NoGraspFound(f"the assembly pose is in collision: {b.name} is "
                                       f"{depth * 1000:.1f} mm inside {o.name}")

    def place_symmetries(self, scene: SceneEstimate) -> list[np.ndarray]:
        """Symmetries S of the target (identity first) giving equivalent place poses."""
        return scene.target.symmetry_transforms(n_continuous=12)

    def plan(self, scene: SceneEstimate) -> list[PlannedGrasp]:
        """Feasible grasps, best first. Raises :class:`NoGraspFound` / :class:`IKInfeasible`."""
        cfg = self.cfg
        self.check_assembly_pose(scene)
        cands, why = candidates(scene, cfg)
        if not cands:
            raise NoGraspFound(f"no grasp candidate for the {scene.target.type}: " + "; ".join(why))
        chk = self.checker(scene)
        chk_g = self.checker(scene, at_target=True)
        T_wt, T_wt_est, T_wa = scene.T_world_target, scene.T_world_target_est, scene.T_world_assembly
        radial_g = T_wt[:3, 3].copy()
        radial_g[2] = 0.0
        radial_g /= max(np.linalg.norm(radial_g), 1e-9)
        radial_p = T_wa[:3, 3].copy()
        radial_p[2] = 0.0
        radial_p /= max(np.linalg.norm(radial_p), 1e-9)
        pairs = []
        for ci, c in enumerate(cands):
            T_wg = T_wt @ c.T_block_tcp
            T_t_tcp = invert(T_wt_est) @ T_wg
            for S in self.place_symmetries(scene):
                T_wp = T_wa @ S @ T_t_tcp
                if c.kind == "top" and T_wp[:3, 2] @ scene.up > -0.9:
                    continue
                if c.kind == "side" and (abs(T_wp[:3, 2] @ scene.up) > 0.2 or T_wp[:3, 0] @ scene.up < 0.8):
                    continue
                # an off-centre hold is a last resort, except beside a base, where it is what
                # lets the block reach the base (without it the pads keep it a few mm short)
                prior = float(-T_wg[:3, 0] @ radial_g) + float(-T_wp[:3, 0] @ radial_p) - (1.5 if c.kind == "side" else 0.0) \
                    - (4.5 if c.tilt else 0.0) - (1.0 if c.shift and not scene.side else 0.0) \
                    - 2.0 * max(0.0, 1.0 - pad_contact(scene, c) / SHORT_CONTACT)
                pairs.append((prior, ci, S, T_wg, T_wp, T_t_tcp))
        pairs.sort(key=lambda x: -x[0])
        q_grasp_cache: dict = {}
        found: list[PlannedGrasp] = []
        reasons: dict[str, int] = {}
        ik_fail_pose: np.ndarray | None = None
        evaluated = 0
        for prior, ci, S, T_wg, T_wp, T_t_tcp in pairs:
            if len(found) >= cfg.max_candidates or evaluated >= (60 if found else 120):
                break
            c = cands[ci]
            if ci not in q_grasp_cache:
                width = min(c.extent + cfg.open_margin, g.STROKE)
                hit = chk_g.pose_collision(T_wg, width)
                if hit:
                    q_grasp_cache[ci] = f"grasp collision: {hit}"
                else:
                    evaluated += 1
                    q = self.ik.try_solve(T_wg, thorough=False)
                    if q is None:
                        ik_fail_pose = T_wg
                        q_grasp_cache[ci] = "grasp pose unreachable (IK)"
                    else:
                        hit = chk_g.arm_collision(q)
                        q_grasp_cache[ci] = q if not hit else f"arm collision at grasp: {hit}"
            qg = q_grasp_cache[ci]
            if isinstance(qg, str):
                reasons[qg] = reasons.get(qg, 0) + 1
                continue
            hit, standoff = place_clearance(chk, T_wp, c.extent, min(c.extent + cfg.open_margin, g.STROKE), scene)
            if hit:
                reasons[f"place collision: {hit}"] = reasons.get(f"place collision: {hit}", 0) + 1
                continue
            hit, _ = clear_lane(chk, T_wp, invert(S @ T_t_tcp), c.extent, standoff, scene, cfg)
            if hit:
                reasons[f"final approach obstructed: {hit}"] = reasons.get(f"final approach obstructed: {hit}", 0) + 1
                continue
            evaluated += 1
            qp = self.ik.try_solve(T_wp, thorough=False)
            if qp is None:
                ik_fail_pose = T_wp
                reasons["place pose unreachable (IK)"] = reasons.get("place pose unreachable (IK)", 0) + 1
                continue
            hit = chk.arm_collision(qp)
            if hit:
                reasons[f"arm collision at place: {hit}"] = reasons.get(f"arm collision at place: {hit}", 0) + 1
                continue
            if ("pre", ci) not in q_grasp_cache:  # the straight approach starts here: reachable too
                T_pg = T_wg.copy()
                T_pg[:3, 3] -= T_wg[:3, 2] * cfg.pregrasp_offset
                evaluated += 1
                q_grasp_cache[("pre", ci)] = self.ik.try_solve(T_pg, qg, thorough=False) is not None
            if not q_grasp_cache[("pre", ci)]:
                reasons["pre-grasp pose unreachable (IK)"] = reasons.get("pre-grasp pose unreachable (IK)", 0) + 1
                continue
            lim = min(self.robot.limit_distance(qg), self.robot.limit_distance(qp)) / 0.5
            man = min(self.robot.manipulability(qg), self.robot.manipulability(qp)) / 0.12
            score = float(np.clip(0.45 * min(lim, 1.0) + 0.45 * min(man, 1.0) + 0.05 * (prior + 2) / 4
                                  + (0.05 if c.kind == "top" else 0.0) - (0.05 if c.tilt else 0.0)
                                  - (0.03 if c.shift else 0.0)
                                  - 0.1 * standoff / max(STANDOFFS), 0.0, 1.0))
            # a short pad contact (the high grasp above a tall base) resists the block turning
            # in the hand only by friction over a small patch (measured: a peg held by its top
            # 6.5 mm tilts in transport and falls over at release; squeezing harder only makes
            # the pads sink in): worse than a release a few mm short
            score -= 0.2 * max(0.0, 1.0 - pad_contact(scene, c) / SHORT_CONTACT)
            score += FIT_AXIS_BONUS * fits_across_tight_axis(scene, c)
            grasp = Grasp(T_world_tcp_grasp=T_wg, T_target_tcp=S @ T_t_tcp, T_world_tcp_place=T_wp,
                          width=min(c.extent + cfg.open_margin, g.STROKE), force=cfg.grip_force, score=score)
            found.append(PlannedGrasp(grasp, qg, qp, c.kind, score))
        if not found:
            summary = "; ".join(f"{k} ×{v}" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1])[:4])
            if reasons and all("IK" in k for k in reasons) and ik_fail_pose is not None:
                raise IKInfeasible(f"the {scene.target.type} cannot be grasped and placed: every candidate is "
                                   f"out of reach ({summary}); e.g. TCP at {np.round(ik_fail_pose[:3, 3], 3).tolist()} m",
                                   T_world_tcp=ik_fail_pose)
            raise NoGraspFound(f"no feasible grasp of the {scene.target.type} out of {len(cands)} candidates: {summary}")
        found.sort(key=lambda pg: -pg.score)
        log.debug("grasps ranked", n=len(found), best=round(float(found[0].score), 3), kind=found[0].kind)
        return found

"""Collision checks of the arm, the gripper and the held block against the support plane, the
known blocks and the arm itself — with pinocchio and coal, without the simulator.

The robot is its URDF's collision geometry (:mod:`~cell.plugins.motion.pinocchio.link_geometry`:
the convex hulls of the iiwa link meshes, the gripper body, the camera housing) plus the pads
and knuckles at the commanded opening. The planner's scene is only what the request estimated:
the support plane(s) as half-spaces, the target and base blocks as their catalogue primitives
(boxes and exact cylinders, :mod:`~cell.plugins.motion.pinocchio.shapes`). Margins are
distances: a pair collides when its shapes come closer than the pair's margin (coal's
``security_margin``). Checks at a joint configuration run in C++
(``pinocchio.computeCollisions``); checks of a TCP pose alone (grasp screening) go pair by pair.

Self-collision pairs: arm links three or more joints apart (links two apart meet only through
their convex hulls: at A6's ±120° limit the hulls of links 5 and 7 touch, the links do not), and
the hand (gripper, camera, pads, held block) against links 0–5. Pairs already in contact at the zero configuration (parts that
touch by construction) are left out. The support plane is checked against links 3–7 and the hand
(links 0–2 stand on the robot's mount and cannot reach the table).
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin
import structlog

from cell.core.robot import description as desc
from cell.core.robot import gripper as g
from cell.plugins.motion.pinocchio.link_geometry import HAND, LINKS
from cell.plugins.motion.pinocchio.model import RobotModel
from cell.plugins.motion.pinocchio.shapes import (
    Box,
    Plane,
    box_plane_distance,
    coal_shape,
    coal_transform,
    gripper_boxes,
)

log = structlog.get_logger(__name__)

PLANE_LINKS: tuple[str, ...] = LINKS[3:]
"""Arm links checked against the support plane."""
SELF_LINKS: tuple[str, ...] = LINKS[:6]
"""Arm links the hand and the held block are checked against."""
FINGER_PARTS: tuple[str, ...] = ("pad_left", "knuckle_left", "pad_right", "knuckle_right")


def _se3(T: np.ndarray) -> pin.SE3:
    return pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def _held_key(held: list[Box], T_tcp_held: list[np.ndarray]) -> tuple:
    return tuple((b.name, bool(b.round), np.asarray(b.half, dtype=np.float64).round(9).tobytes(),
                  np.asarray(T, dtype=np.float64).round(9).tobytes()) for b, T in zip(held, T_tcp_held))


@dataclass
class _HeldSlot:
    """Geometry objects and collision pairs of one held-block shape set."""

    objects: list[int]
    pairs: list[int]


class CollisionChecker:
    """Checks robot configurations and gripper poses against the support plane(s), obstacle
    blocks and the robot itself.

    ``plane``: the support plane(s); ``obstacles``: shapes of the known blocks (the base; the
    target when it is not held); ``plane_margin`` / ``block_margin`` / ``self_margin``: the
    clearances (m) kept from the plane, the blocks and the arm's own links.
    """

    def __init__(self, robot: RobotModel, plane: Plane | list[Plane], obstacles: list[Box], *,
                 plane_margin: float = 0.004, block_margin: float = 0.002, self_margin: float = 0.0) -> None:
        self.robot = robot
        self.planes = list(plane) if isinstance(plane, (list, tuple)) else [plane]
        self.obstacles = list(obstacles)
        self.plane_margin = plane_margin
        self.block_margin = block_margin
        self.self_margin = self_margin
        self.place_margin = min(block_margin, 0.0005)
        tcp = robot.model.frames[robot.tcp_id]
        self._tcp_joint = int(tcp.parentJoint)
        self._T_joint_tcp = np.array(tcp.placement.homogeneous)
        shapes = robot.link_shapes()
        cam = next(s for s in shapes if s.name == desc.CAMERA)
        T_tcp_joint = np.linalg.inv(self._T_joint_tcp)
        self._T_tcp_cam = T_tcp_joint @ np.array(cam.placement.homogeneous)
        self._cam_half = np.asarray(cam.geometry.halfSide, dtype=np.float64)
        self._width: float | None = None
        self._hand_cache: dict[float, tuple[list[str], np.ndarray, np.ndarray]] = {}
        self._held: dict[tuple, _HeldSlot] = {}
        self._held_active: tuple | None = None
        self._build(shapes)

    # -- the geometry model ------------------------------------------------------------------
    def _build(self, shapes: tuple) -> None:
        gm = pin.GeometryModel()
        self._names: list[str] = []
        self._index: dict[str, int] = {}

        def add(name: str, joint: int, placement: pin.SE3, geometry: object) -> int:
            k = gm.addGeometryObject(pin.GeometryObject(name, joint, placement, geometry))
            self._names.append(name)
            self._index[name] = k
            return k

        for s in shapes:
            add(s.name, s.joint, s.placement, s.geometry)
        for b in gripper_boxes(np.eye(4), g.STROKE):
            if b.name in FINGER_PARTS:
                add(b.name, self._tcp_joint, _se3(self._T_joint_tcp @ b.T), coal_shape(b))
        self._plane_ids = [add("support plane", 0, pin.SE3.Identity(), pl.halfspace()) for pl in self.planes]
        self._obstacle_ids = [add(o.name, 0, _se3(o.T), coal_shape(o)) for o in self.obstacles]
        self.geom = gm
        self._margins: list[float] = []
        hand = list(HAND) + list(FINGER_PARTS)
        self._hand_world: list[int] = []
        for name in list(PLANE_LINKS) + hand:
            for p in self._plane_ids:
                k = self._pair(self._index[name], p, self.plane_margin)
                if name in hand:
                    self._hand_world.append(k)
        for name in list(LINKS[1:]) + hand:
            for o in self._obstacle_ids:
                k = self._pair(self._index[name], o, self.block_margin)
                if name in hand:
                    self._hand_world.append(k)
        candidates = [(a, b) for i, a in enumerate(LINKS) for b in LINKS[i + 3:]]
        candidates += [(a, h) for a in SELF_LINKS for h in hand]
        data = pin.GeometryData(gm)
        zero = pin.neutral(self.robot.model)
        pin.updateGeometryPlacements(self.robot.model, self.robot.data, gm, data, zero)
        for na, nb in candidates:
            ia, ib = self._index[na], self._index[nb]
            req, res = coal.CollisionRequest(), coal.CollisionResult()
            req.security_margin = self.self_margin
            if coal.collide(gm.geometryObjects[ia].geometry, _coal_tf(data.oMg[ia]),
                            gm.geometryObjects[ib].geometry, _coal_tf(data.oMg[ib]), req, res):
                log.debug("self-collision pair left out: in contact at the zero configuration", a=na, b=nb)
                continue
            self._pair(ia, ib, self.self_margin)
        self._refresh_data()

    def _pair(self, a: int, b: int, margin: float) -> int:
        self.geom.addCollisionPair(pin.CollisionPair(a, b))
        self._margins.append(margin)
        return len(self._margins) - 1

    def _refresh_data(self) -> None:
        self.gdata = pin.GeometryData(self.geom)
        self.gdata_arm = pin.GeometryData(self.geom)  # the arm alone: no hand-world, no held pairs
        for gd in (self.gdata, self.gdata_arm):
            for k, m in enumerate(self._margins):
                gd.collisionRequests[k].security_margin = m
        for key, slot in self._held.items():
            for k in slot.pairs:
                self.gdata_arm.deactivateCollisionPair(k)
                if key != self._held_active:
                    self.gdata.deactivateCollisionPair(k)
        for k in self._hand_world:
            self.gdata_arm.deactivateCollisionPair(k)

    def _set_width(self, width: float) -> None:
        if self._width is not None and abs(self._width - width) < 1e-9:
            return
        for b in gripper_boxes(np.eye(4), width):
            if b.name in FINGER_PARTS:
                self.geom.geometryObjects[self._index[b.name]].placement = _se3(self._T_joint_tcp @ b.T)
        self._width = width

    def _set_held(self, held: list[Box] | None, T_tcp_held: list[np.ndarray] | None) -> None:
        key = _held_key(held, list(T_tcp_held or [])) if held else None
        if key == self._held_active:
            return
        if key is not None and key not in self._held:
            objs, pairs = [], []
            hand = [self._index[n] for n in list(SELF_LINKS)]
            for b, T in zip(held or [], T_tcp_held or []):
                k = self.geom.addGeometryObject(pin.GeometryObject(
                    f"held {b.name}", self._tcp_joint, _se3(self._T_joint_tcp @ np.asarray(T)), coal_shape(b)))
                self._names.append(f"held {b.name}")
                objs.append(k)
                for p in self._plane_ids:
                    pairs.append(self._pair(k, p, self.plane_margin))
                for o in self._obstacle_ids:
                    pairs.append(self._pair(k, o, self.block_margin))
                for h in hand:
                    pairs.append(self._pair(k, h, self.self_margin))
            self._held[key] = _HeldSlot(objs, pairs)
            self._held_active = key
            self._refresh_data()
            return
        for k in self._held[self._held_active].pairs if self._held_active is not None else []:
            self.gdata.deactivateCollisionPair(k)
        for k in self._held[key].pairs if key is not None else []:
            self.gdata.activateCollisionPair(k)
        self._held_active = key

    # -- queries -----------------------------------------------------------------------------
    def _first_hit(self, gd: pin.GeometryData) -> str | None:
        for k, res in enumerate(gd.collisionResults):
            if res.isCollision() and gd.activeCollisionPairs[k]:
                pair = self.geom.collisionPairs[k]
                return f"{self._names[pair.first]} vs {self._names[pair.second]}"
        return None

    def config_collision(self, q: np.ndarray, width: float, held: list[Box] | None = None,
                         T_tcp_held: list[np.ndarray] | None = None) -> str | None:
        """Name of the first colliding pair (``"iiwa_link_5 vs base[0]"``, ``"pad_left vs
        support plane"``, ``"held target[0] vs base[1]"``…) of the arm, the hand with fingers at
        ``width`` (m) and the held block (``held`` shapes at ``T_tcp_held``, their poses in the
        TCP frame) at joints ``q`` (rad), or None."""
        self._set_width(width)
        self._set_held(held, T_tcp_held)
        rm = self.robot
        if not pin.computeCollisions(rm.model, rm.data, self.geom, self.gdata, np.asarray(q, dtype=np.float64), False):
            return None
        return self._first_hit(self.gdata)

    def arm_collision(self, q: np.ndarray) -> str | None:
        """Name of the first colliding pair of the arm links (with the plane, the blocks and each
        other, and the hand against the links) at joints ``q`` (rad), or None. The hand against
        the scene is :meth:`pose_collision`'s."""
        rm = self.robot
        if not pin.computeCollisions(rm.model, rm.data, self.geom, self.gdata_arm, np.asarray(q, dtype=np.float64), False):
            return None
        return self._first_hit(self.gdata_arm)

    def clearance(self, q: np.ndarray, width: float) -> tuple[float, str]:
        """(smallest distance m, pair name) over every active pair at joints ``q`` (rad) with the
        fingers at ``width`` (m) and the last held block, margins not subtracted."""
        self._set_width(width)
        rm = self.robot
        pin.updateGeometryPlacements(rm.model, rm.data, self.geom, self.gdata, np.asarray(q, dtype=np.float64))
        pin.computeDistances(self.geom, self.gdata)
        best, name = np.inf, ""
        for k, res in enumerate(self.gdata.distanceResults):
            if self.gdata.activeCollisionPairs[k] and res.min_distance < best:
                pair = self.geom.collisionPairs[k]
                best, name = float(res.min_distance), f"{self._names[pair.first]} vs {self._names[pair.second]}"
        return best, name

    def _hand_local(self, width: float) -> tuple[list[str], np.ndarray, np.ndarray]:
        key = round(float(width), 9)
        hit = self._hand_cache.get(key)
        if hit is None:
            boxes = gripper_boxes(np.eye(4), width) + [Box(self._T_tcp_cam, self._cam_half, "camera housing")]
            hit = ([b.name for b in boxes], np.array([b.T for b in boxes]), np.array([b.half for b in boxes]))
            if len(self._hand_cache) > 64:
                self._hand_cache.clear()
            self._hand_cache[key] = hit
        return hit

    def pose_collision(self, T_world_tcp: np.ndarray, width: float, held: list[Box] | None = None,
                       T_tcp_held: list[np.ndarray] | None = None, *, obstacles: list[Box] | None = None,
                       held_plane_margin: float | None = None, held_block_margin: float | None = None,
                       place: bool = False) -> str | None:
        """Name of the first colliding part of the hand (+ held block) at ``T_world_tcp`` with
        fingers at ``width`` (m), or None — the arm is not considered. ``held`` /
        ``T_tcp_held``: held block shapes given by their pose in the TCP frame. Margins for the
        held block default to the checker's. ``place``: at the assembly pose the fingers may
        come within :attr:`place_margin` of the base (the block itself touches it)."""
        obs = self.obstacles if obstacles is None else obstacles
        bm = self.place_margin if place else self.block_margin
        T_world_tcp = np.asarray(T_world_tcp, dtype=np.float64)
        names, T_local, half = self._hand_local(width)
        R, t = T_world_tcp[:3, :3], T_world_tcp[:3, 3]
        C = T_local[:, :3, 3] @ R.T + t                                   # part centres, world
        for pl in self.planes:                                           # exact for boxes
            m = R.T @ pl.normal
            support = np.sum(np.abs(np.einsum("kij,i->kj", T_local[:, :3, :3], m)) * half, axis=1)
            low = (C - pl.point) @ pl.normal - support
            bad = np.flatnonzero(low < self.plane_margin)
            if bad.size:
                return f"{names[int(bad[0])]} vs support plane"
        parts = [(n, T_world_tcp @ T, h, False, bm, "") for n, T, h in zip(names, T_local, half)]
        hpm = self.plane_margin if held_plane_margin is None else held_plane_margin
        hbm = self.block_margin if held_block_margin is None else held_block_margin
        for hb, T_th in zip(held or [], T_tcp_held or []):
            box = Box(T_world_tcp @ T_th, hb.half, hb.name, hb.round)
            if min(box_plane_distance(box, pl) for pl in self.planes) < hpm:
                return f"held {hb.name} vs support plane"
            parts.append((hb.name, box.T, np.asarray(hb.half, dtype=np.float64), bool(hb.round), hbm, "held "))
        if not obs:
            return None
        centres = np.array([p[1][:3, 3] for p in parts])
        radii = np.array([float(np.linalg.norm(p[2])) for p in parts])
        oc = np.array([o.T[:3, 3] for o in obs])
        orad = np.array([float(np.linalg.norm(o.half)) for o in obs])
        margins = np.array([p[4] for p in parts])
        near = np.linalg.norm(centres[:, None, :] - oc[None, :, :], axis=2) <= radii[:, None] + orad[None, :] + margins[:, None]
        req, res = coal.CollisionRequest(), coal.CollisionResult()
        for i, j in np.argwhere(near):
            name, T, h, rnd, margin, prefix = parts[int(i)]
            o = obs[int(j)]
            req.security_margin = margin
            res.clear()
            if coal.collide(coal_shape(Box(T, h, name, rnd)), coal_transform(T), coal_shape(o), coal_transform(o.T), req, res):
                return f"{prefix}{name} vs {o.name}"
        return None


def _coal_tf(M: pin.SE3) -> coal.Transform3s:
    return coal.Transform3s(np.ascontiguousarray(M.rotation), np.ascontiguousarray(M.translation))

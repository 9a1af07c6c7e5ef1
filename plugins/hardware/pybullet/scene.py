"""Seeded scenes of the simulated cell: 2–8 blocks dropped onto a tilted support plane.

Frames: ``world`` is the robot base frame (z up, the arm stands at the origin on the floor
z = 0). The support plane's frame ``plane`` has its origin at the centre of the plane's top
surface and z along its normal; blocks rest on it upright (their bottom face on the plane).
A :class:`SceneSpec` is pure data sampled from a seed; :func:`build_scene` makes it physical.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from cell.core.assembly.catalog import valid_combinations
from cell.core.blocks.catalog import BlockSpec, get_block
from cell.core.blocks.vocabulary import BLOCK_TYPES, COLORS, check_type
from cell.core.data.actions import ACTIONS
from cell.core.errors import ValidationError
from cell.core.geometry import make_transform, rot_axis_angle, rot_z
from cell.core.survey import Workspace
from cell.plugins.hardware.pybullet.bodies import create_block_body, get_block_pose
from cell.plugins.hardware.pybullet.textures import texture_paths


@dataclass(frozen=True)
class SceneConfig:
    """Ranges scenes are sampled from (SI units; angles in degrees for readability).

    ``gradient_deg``: tilt of the support plane; ``plane_height``: height of its centre (m);
    ``plane_x`` / ``plane_y``: its centre in the world (m); ``spread``: half-width of the
    square (plane frame, m) blocks are dropped in, the base included (it is not kept near the
    middle). Where the camera looks from is not part of a scene: see :mod:`cell.core.survey`.
    """

    min_blocks: int = 2
    max_blocks: int = 8
    gradient_deg: tuple[float, float] = (0.0, 15.0)
    plane_height: tuple[float, float] = (0.0, 0.12)
    plane_x: tuple[float, float] = (0.55, 0.65)
    plane_y: tuple[float, float] = (-0.08, 0.08)
    plane_size: float = 0.5
    spread: float = 0.14
    drop_height: tuple[float, float] = (0.002, 0.02)
    textured_plane: bool = True
    settle_time: float = 1.5
    settle_dt: float = 1.0 / 240.0

    def __post_init__(self) -> None:
        if not 1 <= self.min_blocks <= self.max_blocks:
            raise ValidationError("need 1 ≤ min_blocks ≤ max_blocks", field="min_blocks")
        if self.min_blocks < 2:
            raise ValidationError("a scene needs at least the target and the base (min_blocks ≥ 2)", field="min_blocks")


def workspace_of(config: SceneConfig) -> Workspace:
    """The world rectangle every block of a scene sampled with ``config`` lies in: the
    plane-centre ranges grown by the drop square at any yaw (``spread`` · √2); ``z`` at
    the middle of the plane heights."""
    r = config.spread * float(np.sqrt(2.0))
    return Workspace(centre_xy=(0.5 * sum(config.plane_x), 0.5 * sum(config.plane_y)),
                     half_xy=(0.5 * (config.plane_x[1] - config.plane_x[0]) + r,
                              0.5 * (config.plane_y[1] - config.plane_y[0]) + r),
                     z=0.5 * sum(config.plane_height))


@dataclass(frozen=True)
class BlockPlacement:
    """A block to drop: scene ``id`` (1-based), ``type``, ``color`` and its drop pose on the
    plane (``xy`` in the plane frame, m; ``yaw`` about the plane normal, rad)."""

    id: int
    type: str
    color: str
    xy: tuple[float, float]
    yaw: float
    drop: float


@dataclass(frozen=True)
class SceneSpec:
    """A sampled scene: plane pose and look, the blocks, and the task's target / base ids and
    action."""

    seed: int
    T_world_plane: np.ndarray
    plane_rgb: tuple[float, float, float]
    plane_texture: int | None
    blocks: tuple[BlockPlacement, ...]
    target_id: int
    base_id: int
    action: str
    attempt: int = 0

    def block(self, block_id: int) -> BlockPlacement:
        """The placement with scene id ``block_id``."""
        for b in self.blocks:
            if b.id == block_id:
                return b
        raise ValidationError(f"no block with id {block_id} in the scene", field="id", value=block_id)


def _footprint_radius(spec: BlockSpec) -> float:
    hx, hy = spec.half_extents[:2]
    return float(np.hypot(hx, hy))


def sample_scene(seed: int, config: SceneConfig = SceneConfig(), *, target_type: str | None = None,
                 attempt: int = 0) -> SceneSpec:
    """Sample a scene from ``seed`` (same seed and attempt → same scene).

    ``target_type`` forces the type of the block to pick (episode evaluation balances over
    types). The layout keeps blocks apart and keeps the assembly region next to the base free.
    """
    rng = np.random.default_rng([int(seed), int(attempt)])
    combos = valid_combinations()
    if target_type is not None:
        check_type(target_type)
        combos = [c for c in combos if c[1] == target_type]
        if not combos:
            raise ValidationError(f"no valid assembly has target type {target_type!r}", field="target_type")
    # actions balanced first (insert and combine have one pair each), then a valid pair
    actions = sorted({c[2] for c in combos}, key=ACTIONS.index)
    action = actions[int(rng.integers(len(actions)))]
    pairs = [c for c in combos if c[2] == action]
    base_type, tgt_type, _ = pairs[int(rng.integers(len(pairs)))]
    theta = np.deg2rad(rng.uniform(*config.gradient_deg))
    phi = rng.uniform(-np.pi, np.pi)
    centre = np.array([rng.uniform(*config.plane_x), rng.uniform(*config.plane_y), rng.uniform(*config.plane_height)])
    R = rot_axis_angle(np.array([np.cos(phi), np.sin(phi), 0.0]), theta) @ rot_z(rng.uniform(-np.pi, np.pi))
    T_world_plane = make_transform(R, centre)
    n = int(rng.integers(config.min_blocks, config.max_blocks + 1))
    types = [tgt_type, base_type] + [BLOCK_TYPES[int(i)] for i in rng.integers(len(BLOCK_TYPES), size=n - 2)]
    color_names = list(COLORS)
    colors = [color_names[int(i)] for i in rng.integers(len(color_names), size=n)]
    # the base anywhere but the rim (the assembled target must fit on the plane); room around it
    specs = [get_block(t) for t in types]
    radii = [_footprint_radius(s) for s in specs]
    base_xy = rng.uniform(-0.6 * config.spread, 0.6 * config.spread, size=2)
    placed: list[tuple[np.ndarray, float]] = [(base_xy, radii[1])]
    if action in ("front", "right", "left", "back"):  # the side the target goes to must stay free
        keep_out = radii[1] + 2 * float(np.max(specs[0].half_extents[:2])) + 0.008
    else:
        keep_out = radii[1] + 0.015
    placed_xy: dict[int, np.ndarray] = {1: base_xy}
    for i in [0] + list(range(2, n)):
        for _ in range(300):
            xy = rng.uniform(-config.spread, config.spread, size=2)
            if np.linalg.norm(xy - base_xy) < keep_out + radii[i]:
                continue
            if all(np.linalg.norm(xy - q) >= radii[i] + r + 0.012 for q, r in placed):
                placed.append((xy, radii[i]))
                placed_xy[i] = xy
                break
        else:
            if i == 0:
                raise ValidationError("could not place the target apart from the base; raise spread")
            # a distractor that does not fit is left out
    keep = sorted(placed_xy)
    blocks = tuple(
        BlockPlacement(id=k + 1, type=types[i], color=colors[i], xy=(float(placed_xy[i][0]), float(placed_xy[i][1])),
                       yaw=float(rng.uniform(-np.pi, np.pi)), drop=float(rng.uniform(*config.drop_height)))
        for k, i in enumerate(keep))
    u = rng.uniform(0.25, 0.85, size=3)
    plane_rgb = (float(u[0]), float(u[1]), float(u[2]))
    texture = int(rng.integers(len(texture_paths()))) if config.textured_plane and rng.uniform() < 0.7 else None
    return SceneSpec(seed=int(seed), T_world_plane=T_world_plane, plane_rgb=plane_rgb, plane_texture=texture,
                     blocks=blocks, target_id=1, base_id=2, action=action, attempt=attempt)


@dataclass
class BuiltScene:
    """A scene in a PyBullet client: body ids by scene block id, the plane body, the specs."""

    spec: SceneSpec
    plane_body: int
    bodies: dict[int, int]
    block_specs: dict[int, BlockSpec]
    textures: dict[int, int] = field(default_factory=dict)

    def T_world_block(self, client: int, block_id: int) -> np.ndarray:
        """Current pose of a block (world, m)."""
        return get_block_pose(client, self.bodies[block_id], self.block_specs[block_id])

    def remove(self, client: int) -> None:
        """Remove the plane and the blocks from the client."""
        for b in list(self.bodies.values()) + [self.plane_body]:
            p.removeBody(b, physicsClientId=client)
        self.bodies.clear()


def _plane_body(client: int, spec: SceneSpec, size: float, texture_cache: dict[int, int]) -> int:
    thick = 0.04
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[size / 2, size / 2, thick / 2], physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[size / 2, size / 2, thick / 2],
                              rgbaColor=[*spec.plane_rgb, 1.0], physicsClientId=client)
    T = spec.T_world_plane @ make_transform(None, [0.0, 0.0, -thick / 2])
    from cell.plugins.hardware.pybullet.robot_sim import pose_to_pybullet
    pos, quat = pose_to_pybullet(T)
    body = p.createMultiBody(0.0, col, vis, pos, quat, physicsClientId=client)
    p.changeDynamics(body, -1, lateralFriction=1.0, spinningFriction=0.001, rollingFriction=0.0,
                     restitution=0.0, physicsClientId=client)
    if spec.plane_texture is not None:
        tid = texture_cache.get(spec.plane_texture)
        if tid is None:
            tid = p.loadTexture(str(texture_paths()[spec.plane_texture]), physicsClientId=client)
            texture_cache[spec.plane_texture] = tid
        p.changeVisualShape(body, -1, textureUniqueId=tid, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    return body


def build_scene(client: int, spec: SceneSpec, config: SceneConfig = SceneConfig(), *,
                texture_cache: dict[int, int] | None = None, restore_dt: float | None = None) -> BuiltScene:
    """Create the plane and drop the blocks into PyBullet ``client``, then let physics settle
    them (at ``config.settle_dt`` for at most ``config.settle_time`` s; the client's time step is
    restored to ``restore_dt`` afterwards when given)."""
    cache = texture_cache if texture_cache is not None else {}
    plane = _plane_body(client, spec, config.plane_size, cache)
    bodies: dict[int, int] = {}
    specs: dict[int, BlockSpec] = {}
    for b in spec.blocks:
        bs = get_block(b.type)
        T_plane_block = make_transform(rot_z(b.yaw), [b.xy[0], b.xy[1], bs.half_extents[2] + b.drop])
        red, green, blue = COLORS[b.color]
        rgba = (red / 255.0, green / 255.0, blue / 255.0, 1.0)
        bodies[b.id] = create_block_body(client, bs, rgba, spec.T_world_plane @ T_plane_block)
        specs[b.id] = bs
    p.setPhysicsEngineParameter(fixedTimeStep=config.settle_dt, physicsClientId=client)
    steps = int(config.settle_time / config.settle_dt)
    for k in range(steps):
        p.stepSimulation(physicsClientId=client)
        if k >= 24 and k % 12 == 0:
            moving = False
            for body in bodies.values():
                v, w = p.getBaseVelocity(body, physicsClientId=client)
                if np.linalg.norm(v) > 2e-3 or np.linalg.norm(w) > 2e-2:
                    moving = True
                    break
            if not moving:
                break
    if restore_dt is not None:
        p.setPhysicsEngineParameter(fixedTimeStep=restore_dt, physicsClientId=client)
    return BuiltScene(spec=spec, plane_body=plane, bodies=bodies, block_specs=specs, textures=cache)


def upright_and_on_plane(client: int, scene: BuiltScene, *, max_tilt_deg: float = 10.0,
                         plane_size: float = 0.5) -> bool:
    """True when every block stands on its bottom face (z within ``max_tilt_deg`` of the plane
    normal) and rests on the plane (its centre about half a height above it)."""
    n = scene.spec.T_world_plane[:3, 2]
    o = scene.spec.T_world_plane[:3, 3]
    for bid in scene.bodies:
        T = scene.T_world_block(client, bid)
        if np.degrees(np.arccos(np.clip(T[:3, 2] @ n, -1, 1))) > max_tilt_deg:
            return False
        h = float((T[:3, 3] - o) @ n)
        half = scene.block_specs[bid].half_extents[2]
        if abs(h - half) > 0.004:
            return False
        local = scene.spec.T_world_plane[:3, :3].T @ (T[:3, 3] - o)
        if np.max(np.abs(local[:2])) > 0.5 * plane_size - 0.03:
            return False
    return True

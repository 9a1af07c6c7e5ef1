"""What the photoreal renderer draws, as plain data taken from the simulated cell after the
blocks have settled: the blocks (catalogue type, colour, pose), the support plane, the floor, the
camera and the light direction. Nothing here imports Blender.

Frames and units: ``world`` is the simulator's world (z up, floor z = 0), poses are 4×4 float64
``T_world_x`` in metres; ``K`` is the OpenCV camera matrix (px), ``T_world_cam`` the OpenCV
camera pose.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cell.core.errors import ValidationError

FLOOR_INDEX = 101
"""Object-index pass value of the floor."""
PLANE_INDEX = 100
"""Object-index pass value of the support plane (blocks have their scene block id, 1 … 8)."""


@dataclass(frozen=True)
class PhotoBlock:
    """A block to draw: scene ``block_id`` (also its object-index pass value), catalogue
    ``type``, colour name ``color`` and pose ``T_world_block``."""

    block_id: int
    type: str
    color: str
    T_world_block: np.ndarray


@dataclass(frozen=True)
class PhotoScene:
    """One image's scene. ``T_world_plane``: the top centre of the support plane (its box is
    ``plane_size`` × ``plane_size`` × ``plane_thickness`` m below it), ``plane_rgb`` its
    simulator colour (0–1, the base of the table's tint); ``floor_half_size`` (m): the floor
    square z = 0 around the origin; ``near`` / ``far`` (m): the depth range (beyond: no
    measurement, 0); ``light_direction``: towards the light (world), ``light_color`` RGB 0–1."""

    blocks: tuple[PhotoBlock, ...]
    T_world_plane: np.ndarray
    plane_size: float
    plane_thickness: float
    plane_rgb: tuple[float, float, float]
    floor_half_size: float
    K: np.ndarray
    width: int
    height: int
    T_world_cam: np.ndarray
    near: float
    far: float
    light_direction: tuple[float, float, float]
    light_color: tuple[float, float, float]


PLANE_THICKNESS = 0.04
"""Thickness (m) of the simulator's support plane box (:func:`cell.plugins.hardware.pybullet.scene._plane_body`)."""
FLOOR_HALF_SIZE = 3.0
"""Half size (m) of the simulator's floor square."""


def photo_scene_from_world(world: Any, T_world_cam: np.ndarray, *, near: float = 0.05, far: float = 3.0) -> PhotoScene:
    """The :class:`PhotoScene` of the current scene of a
    :class:`~cell.plugins.hardware.pybullet.world.PyBulletWorld` seen from ``T_world_cam``
    (the settled block poses are read from the physics client)."""
    scene = world.scene
    if scene is None:
        raise ValidationError("the world has no scene: reset it first", field="world")
    blocks = tuple(PhotoBlock(block_id=int(b.id), type=b.type, color=b.color,
                              T_world_block=np.asarray(scene.T_world_block(world.client, b.id), dtype=np.float64))
                   for b in scene.spec.blocks)
    light = world.lighting
    direction = tuple(float(v) for v in (light.direction if light is not None and light.direction is not None
                                         else (0.0, 0.0, 1.0)))
    color = tuple(float(v) for v in (light.color if light is not None and light.color is not None else (1.0, 1.0, 1.0)))
    intr = world.intrinsics
    return PhotoScene(blocks=blocks, T_world_plane=np.asarray(scene.spec.T_world_plane, dtype=np.float64),
                      plane_size=float(world.scene_config.plane_size), plane_thickness=PLANE_THICKNESS,
                      plane_rgb=tuple(float(v) for v in scene.spec.plane_rgb),  # type: ignore[arg-type]
                      floor_half_size=FLOOR_HALF_SIZE, K=np.asarray(intr.K, dtype=np.float64), width=int(intr.width),
                      height=int(intr.height), T_world_cam=np.asarray(T_world_cam, dtype=np.float64), near=float(near),
                      far=float(far), light_direction=direction, light_color=color)  # type: ignore[arg-type]

"""Lights of a photoreal image, drawn from the image's generator: a sun from the scene's light
direction in the light's colour (randomised strength and angular size), a square area light
above the table (randomised power, size, height, tilt and offset) and a dim, slightly tinted
world background as ambient light. Units: sun strength W/m², area power W, lengths m."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cell.plugins.hardware.pybullet.datagen.blender.scene import PhotoScene
from cell.plugins.hardware.pybullet.datagen.config import BlenderConfig


@dataclass(frozen=True)
class LightRig:
    """The drawn lights: sun (direction towards it, colour, strength, angle rad), area light
    (position, the point it faces, size, power) and the ambient colour and strength."""

    sun_direction: np.ndarray
    sun_color: tuple[float, float, float]
    sun_strength: float
    sun_angle: float
    area_position: np.ndarray
    area_target: np.ndarray
    area_size: float
    area_power: float
    ambient_color: tuple[float, float, float]
    ambient_strength: float


def draw_lights(scene: PhotoScene, rng: np.random.Generator, cfg: BlenderConfig) -> LightRig:
    """Draw the lights of ``scene`` (pure: no Blender)."""
    d = np.asarray(scene.light_direction, dtype=np.float64)
    d = d / max(float(np.linalg.norm(d)), 1e-12)
    centre = scene.T_world_plane[:3, 3]
    tilt = np.deg2rad(rng.uniform(*cfg.area_tilt_deg))
    az = rng.uniform(-np.pi, np.pi)
    up = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
    offset = rng.uniform(-cfg.area_offset, cfg.area_offset, 2)
    pos = centre + up * rng.uniform(*cfg.area_height) + np.array([offset[0], offset[1], 0.0])
    tint = 1.0 + rng.uniform(-cfg.ambient_tint, cfg.ambient_tint, 3)
    return LightRig(sun_direction=d, sun_color=tuple(float(v) for v in scene.light_color),  # type: ignore[arg-type]
                    sun_strength=float(rng.uniform(*cfg.sun_strength)),
                    sun_angle=float(np.deg2rad(rng.uniform(*cfg.sun_angle_deg))),
                    area_position=pos, area_target=centre.copy(),
                    area_size=float(rng.uniform(*cfg.area_size)), area_power=float(rng.uniform(*cfg.area_power)),
                    ambient_color=tuple(float(v) for v in np.clip(tint, 0.0, None)),  # type: ignore[arg-type]
                    ambient_strength=float(rng.uniform(*cfg.ambient)))


def _aim(obj: Any, position: np.ndarray, towards: np.ndarray) -> None:
    """Place ``obj`` at ``position`` with its −z axis (where Blender lights shine) along ``towards``."""
    from mathutils import Vector
    obj.location = tuple(float(v) for v in position)
    obj.rotation_mode = "QUATERNION"
    obj.rotation_quaternion = Vector(tuple(float(-v) for v in towards)).to_track_quat("Z", "Y")


def add_lights(bpy: Any, scene: Any, rig: LightRig) -> None:
    """Create the sun, the area light and the world background of ``rig`` in ``scene``."""
    sun = bpy.data.lights.new("sun", "SUN")
    sun.energy = rig.sun_strength
    sun.angle = rig.sun_angle
    sun.color = rig.sun_color
    obj = bpy.data.objects.new("sun", sun)
    scene.collection.objects.link(obj)
    _aim(obj, rig.sun_direction * 5.0, -rig.sun_direction)
    area = bpy.data.lights.new("area", "AREA")
    area.shape = "SQUARE"
    area.size = rig.area_size
    area.energy = rig.area_power
    obj = bpy.data.objects.new("area", area)
    scene.collection.objects.link(obj)
    _aim(obj, rig.area_position, rig.area_target - rig.area_position)
    world = bpy.data.worlds.new("world")
    if world.node_tree is None:  # Blender < 5 creates the tree on demand
        world.use_nodes = True
    bg = next(n for n in world.node_tree.nodes if n.bl_idname == "ShaderNodeBackground")
    bg.inputs["Color"].default_value = (*rig.ambient_color, 1.0)
    bg.inputs["Strength"].default_value = rig.ambient_strength
    scene.world = world

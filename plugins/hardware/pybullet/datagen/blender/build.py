"""The bpy objects of a :class:`~.scene.PhotoScene`: the blocks as the block catalogue's own
triangle meshes (the meshes the simulator renders and the BOP models are written from, flat
shaded), the support plane box, the floor, the camera and the lights."""

from __future__ import annotations

from typing import Any

import numpy as np

from cell.core.blocks.catalog import get_block
from cell.core.blocks.mesh import Mesh
from cell.core.blocks.shapes import box_mesh
from cell.core.blocks.vocabulary import COLORS
from cell.core.geometry import make_transform
from cell.plugins.hardware.pybullet.datagen.blender.camera import add_camera, blender_camera
from cell.plugins.hardware.pybullet.datagen.blender.lighting import add_lights, draw_lights
from cell.plugins.hardware.pybullet.datagen.blender.materials import block_material, floor_material, table_material
from cell.plugins.hardware.pybullet.datagen.blender.scene import FLOOR_INDEX, PLANE_INDEX, PhotoScene
from cell.plugins.hardware.pybullet.datagen.config import BlenderConfig


def add_mesh_object(bpy: Any, scene: Any, name: str, mesh: Mesh, T_world_obj: np.ndarray, material: Any,
                    pass_index: int) -> Any:
    """Link an object with the triangles of ``mesh`` (m, flat shaded) at ``T_world_obj``."""
    from mathutils import Matrix
    data = bpy.data.meshes.new(name)
    data.from_pydata(mesh.vertices.tolist(), [], mesh.faces.tolist())
    data.update()
    data.materials.append(material)
    obj = bpy.data.objects.new(name, data)
    obj.pass_index = int(pass_index)
    scene.collection.objects.link(obj)
    obj.matrix_world = Matrix(np.asarray(T_world_obj, dtype=np.float64).tolist())
    return obj


def _floor_mesh(half: float) -> Mesh:
    h = float(half)
    return Mesh(np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]]), np.array([[0, 1, 2], [0, 2, 3]]))


def build_photo_scene(bpy: Any, scene: Any, photo: PhotoScene, rng: np.random.Generator, cfg: BlenderConfig) -> None:
    """Create every object of ``photo`` in the (empty) bpy ``scene``; materials and lights are
    drawn from ``rng`` in a fixed order."""
    add_mesh_object(bpy, scene, "floor", _floor_mesh(photo.floor_half_size), np.eye(4), floor_material(bpy, rng),
                    FLOOR_INDEX)
    t = photo.plane_thickness
    T_world_box = photo.T_world_plane @ make_transform(None, [0.0, 0.0, -t / 2.0])
    add_mesh_object(bpy, scene, "table", box_mesh((photo.plane_size, photo.plane_size, t)), T_world_box,
                    table_material(bpy, photo.plane_rgb, rng), PLANE_INDEX)
    for b in photo.blocks:
        srgb = tuple(v / 255.0 for v in COLORS[b.color])
        mat = block_material(bpy, f"block_{b.block_id}", srgb, rng, cfg)  # type: ignore[arg-type]
        add_mesh_object(bpy, scene, f"block_{b.block_id}", get_block(b.type).mesh, b.T_world_block, mat, b.block_id)
    add_camera(bpy, scene, blender_camera(photo.K, photo.width, photo.height), photo.T_world_cam,
               near=photo.near, far=photo.far)
    add_lights(bpy, scene, draw_lights(photo, rng, cfg))

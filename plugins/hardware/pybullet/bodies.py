"""PyBullet bodies of the blocks: a compound of the block's convex primitives for collision, the
generated mesh (flat-shaded) for rendering, and mass / inertia from the mesh.

PyBullet reports and sets a base's pose as the pose of its *inertial* frame (the CoM); use
:func:`get_block_pose` / :func:`set_block_pose`, which work with the block frame ``T_world_block``.
Every call passes ``physicsClientId`` explicitly, so several clients can share a process.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from cell.core.blocks.catalog import BlockSpec
from cell.core.blocks.shapes import Box, Cylinder
from cell.core.errors import ValidationError
from cell.core.geometry import check_transform, invert, make_transform

LATERAL_FRICTION = 1.0
SPINNING_FRICTION = 0.002
ROLLING_FRICTION = 1e-4


def quat_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    """PyBullet quaternion (x, y, z, w) of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    return float(x), float(y), float(z), float(w)


def matrix_from_quat(q: tuple[float, float, float, float]) -> np.ndarray:
    """Rotation matrix of a PyBullet quaternion (x, y, z, w)."""
    return np.array(p.getMatrixFromQuaternion(q), dtype=np.float64).reshape(3, 3)


def _inertial_frame(spec: BlockSpec) -> tuple[np.ndarray, np.ndarray]:
    """T_block_com (principal axes; identity rotation when the inertia is already diagonal)
    and the principal moments (kg·m²)."""
    mp = spec.mass_properties
    I = mp.inertia
    off = np.abs(I - np.diag(np.diag(I))).max()
    if off <= 1e-9 * np.abs(I).max():
        R, moments = np.eye(3), np.diag(I).copy()
    else:
        moments, R = np.linalg.eigh(I)
        if np.linalg.det(R) < 0:
            R[:, 0] = -R[:, 0]
    return make_transform(R, mp.com), moments


def _flat_visual_arrays(spec: BlockSpec) -> tuple[list, list, list]:
    """Vertices, indices and normals with every triangle's corners duplicated, so the renderer
    shades faces flat (no normal averaging across the blocks' sharp edges)."""
    tri = spec.mesh.triangles.reshape(-1, 3)
    normals = np.repeat(spec.mesh.face_normals, 3, axis=0)
    return tri.tolist(), list(range(len(tri))), normals.tolist()


def create_block_body(client_id: int, spec: BlockSpec, rgba: tuple[float, float, float, float],
                      T_world_block: np.ndarray, *, static: bool = False) -> int:
    """Create a PyBullet multibody for ``spec`` at ``T_world_block`` (4×4, metres) in the
    physics client ``client_id`` and return its body unique id.

    ``rgba`` colour components are 0..1. ``static`` bodies get mass 0 (fixed). Lateral friction
    is :data:`LATERAL_FRICTION`, spinning / rolling friction small; the inertia is the exact
    inertia of the mesh about its CoM.
    """
    T = check_transform(T_world_block, "T_world_block")
    if len(rgba) != 4:
        raise ValidationError("rgba must have 4 components in 0..1", field="rgba", value=rgba)
    types, radii, halfs, lengths, pos, orn = [], [], [], [], [], []
    for prim in spec.primitives:
        if isinstance(prim, Box):
            types.append(p.GEOM_BOX)
            radii.append(0.0)
            halfs.append((prim.size / 2).tolist())
            lengths.append(0.0)
        elif isinstance(prim, Cylinder):
            types.append(p.GEOM_CYLINDER)
            radii.append(float(prim.radius))
            halfs.append([0.0, 0.0, 0.0])
            lengths.append(float(prim.height))
        else:  # pragma: no cover - new primitive kind without a PyBullet mapping
            raise ValidationError(f"no PyBullet shape for primitive {type(prim).__name__}", field="primitives")
        pos.append(prim.T_block_prim[:3, 3].tolist())
        orn.append(quat_xyzw(prim.T_block_prim[:3, :3]))
    col = p.createCollisionShapeArray(types, radii=radii, halfExtents=halfs, lengths=lengths,
                                      collisionFramePositions=pos, collisionFrameOrientations=orn,
                                      physicsClientId=client_id)
    verts, idx, normals = _flat_visual_arrays(spec)
    vis = p.createVisualShape(p.GEOM_MESH, vertices=verts, indices=idx, normals=normals,
                              rgbaColor=list(map(float, rgba)), physicsClientId=client_id)
    T_block_com, moments = _inertial_frame(spec)
    mass = 0.0 if static else float(spec.mass)
    body = p.createMultiBody(baseMass=mass, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                             basePosition=T[:3, 3].tolist(), baseOrientation=quat_xyzw(T[:3, :3]),
                             baseInertialFramePosition=T_block_com[:3, 3].tolist(),
                             baseInertialFrameOrientation=quat_xyzw(T_block_com[:3, :3]),
                             physicsClientId=client_id)
    kw = dict(lateralFriction=LATERAL_FRICTION, spinningFriction=SPINNING_FRICTION,
              rollingFriction=ROLLING_FRICTION, physicsClientId=client_id)
    if not static:
        kw["localInertiaDiagonal"] = moments.tolist()
    p.changeDynamics(body, -1, **kw)
    return int(body)


def get_block_pose(client_id: int, body_id: int, spec: BlockSpec) -> np.ndarray:
    """Current ``T_world_block`` (4×4, metres) of a body made by :func:`create_block_body`."""
    pos, q = p.getBasePositionAndOrientation(body_id, physicsClientId=client_id)
    T_world_com = make_transform(matrix_from_quat(q), pos)
    return T_world_com @ invert(_inertial_frame(spec)[0])


def set_block_pose(client_id: int, body_id: int, spec: BlockSpec, T_world_block: np.ndarray) -> None:
    """Teleport the body so its block frame is at ``T_world_block`` (4×4, metres); velocities
    are zeroed."""
    T = check_transform(T_world_block, "T_world_block")
    T_world_com = np.asarray(T) @ _inertial_frame(spec)[0]
    p.resetBasePositionAndOrientation(body_id, T_world_com[:3, 3].tolist(), quat_xyzw(T_world_com[:3, :3]),
                                      physicsClientId=client_id)
    p.resetBaseVelocity(body_id, [0, 0, 0], [0, 0, 0], physicsClientId=client_id)

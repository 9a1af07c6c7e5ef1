"""A ChArUco calibration board in the simulated cell: the printed board (texture generated
with OpenCV aruco, mapped 1:1 onto a quad of the board's size) lying on a white stand on the
floor, where a person would put it for a hand-eye calibration.

Set-up only (like placing a real board): the calibration itself never reads the board's pose.
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pybullet as p

from cell.core.calibration.charuco import CharucoBoardSpec
from cell.plugins.hardware.pybullet.bodies import quat_xyzw

MARGIN: float = 0.01
"""White margin (m) around the chessboard area of the printed board."""
PIXELS_PER_METRE: float = 5000.0
"""Texture resolution (0.2 mm per texel)."""


def board_texture(spec: CharucoBoardSpec) -> Path:
    """PNG of the printed board (cached in the temp folder by spec)."""
    key = hashlib.sha1(repr(spec).encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"cell_charuco_{key}.png"
    if not path.exists():
        img = spec.image(PIXELS_PER_METRE, MARGIN)
        tmp = path.with_suffix(".tmp.png")
        cv2.imwrite(str(tmp), cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        tmp.replace(path)
    return path


def place_board(client: int, spec: CharucoBoardSpec, T_world_board: np.ndarray, *,
                stand_height: float = 0.10) -> list[int]:
    """Create the board (printed face towards −z of the board frame, i.e. towards a viewer)
    at ``T_world_board`` (4×4, m; the board frame of :mod:`cell.core.calibration.charuco`) and,
    when ``stand_height`` > 0, a white box under it down to the floor. Returns the body ids."""
    w, h = spec.size
    x0, y0, x1, y1 = -MARGIN, -MARGIN, w + MARGIN, h + MARGIN
    verts = [[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]]
    uvs = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]  # TinyRenderer samples textures bottom-up
    vis = p.createVisualShape(p.GEOM_MESH, vertices=verts, indices=[0, 2, 1, 0, 3, 2], uvs=uvs,
                              normals=[[0.0, 0.0, -1.0]] * 4, physicsClientId=client)
    T = np.asarray(T_world_board, dtype=np.float64)
    body = p.createMultiBody(0, -1, vis, T[:3, 3].tolist(), quat_xyzw(T[:3, :3]), physicsClientId=client)
    tex = p.loadTexture(str(board_texture(spec)), physicsClientId=client)
    p.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    bodies = [int(body)]
    if stand_height > 0:
        centre = T[:3, :3] @ np.array([w / 2, h / 2, 0.0]) + T[:3, 3]
        half = [(w + 2 * MARGIN) / 2, (h + 2 * MARGIN) / 2, (centre[2] - 0.0005) / 2]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
        svis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.93, 0.93, 0.93, 1],
                                   physicsClientId=client)
        yaw = float(np.arctan2(T[1, 0], T[0, 0]))
        stand = p.createMultiBody(0, col, svis, [centre[0], centre[1], half[2]],
                                  p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=client)
        bodies.append(int(stand))
    return bodies


def board_pose_in_view(T_world_cam: np.ndarray, spec: CharucoBoardSpec, height: float) -> np.ndarray:
    """A board pose flat at ``height`` (m) centred where the camera's optical axis meets that
    plane, its x axis along the camera's image x (projected), printed face up."""
    c = T_world_cam[:3, 3]
    z = T_world_cam[:3, 2]
    if z[2] > -0.2:
        raise ValueError("the camera does not look down at the floor")
    s = (height - c[2]) / z[2]
    hit = c + s * z
    x = T_world_cam[:3, 0].copy()
    x[2] = 0.0
    x /= np.linalg.norm(x)
    zb = np.array([0.0, 0.0, -1.0])  # into the board: down
    y = np.cross(zb, x)
    R = np.column_stack([x, y, zb])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = hit - R @ spec.centre
    return T

"""The toy world: two coloured squares on a table seen by a fixed camera 0.5 m above it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data import Camera, CameraIntrinsics, Observation
from cell.core.geometry import make_transform, rot_x

W, H = 160, 120
INTR = CameraIntrinsics(150.0, 150.0, 80.0, 60.0, W, H)
HEIGHT = 0.5  # camera above table, m
T_WORLD_CAM = make_transform(rot_x(np.pi), [0.0, 0.0, HEIGHT])  # looking straight down
COLORS = {"red": (220, 20, 20), "blue": (20, 20, 220)}


@dataclass
class ToyScene:
    """Positions (world, m) of the red (target) and blue (base) squares."""

    red_xy: np.ndarray
    blue_xy: np.ndarray

    @classmethod
    def sample(cls, seed: int) -> "ToyScene":
        rng = np.random.default_rng(seed)
        while True:
            a, b = rng.uniform(-0.12, 0.12, size=(2, 2))
            if np.linalg.norm(a - b) > 0.08:
                return cls(a, b)


def render(scene: ToyScene) -> Observation:
    img = np.full((H, W, 3), 128, np.uint8)
    for name, xy in (("red", scene.red_xy), ("blue", scene.blue_xy)):
        p_cam = np.linalg.inv(T_WORLD_CAM) @ np.array([xy[0], xy[1], 0.0, 1.0])
        u, v = INTR.project(p_cam[None, :3])[0]
        r = 6
        img[int(v) - r:int(v) + r, int(u) - r:int(u) + r] = COLORS[name]
    return Observation(rgb=img, camera=Camera(INTR, T_WORLD_CAM), timestamp=0.0)

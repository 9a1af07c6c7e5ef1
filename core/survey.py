"""Survey views: where the eye-in-hand camera looks before anything has been found.

A real cell cannot aim its camera at blocks it has not seen yet, so the camera poses of an
episode and of every generated image are chosen without the task:

- :func:`survey_camera_poses` gives the fixed survey of a :class:`Workspace`: one wide view
  over its centre, then a ring of closer tiles (nearest-first order) that together cover
  the whole rectangle. All views share one orientation, so "left", "behind" and the side of a
  side action mean the same in every view.
- :func:`sample_camera_pose` draws a camera pose from the documented distribution used for
  training data: a look-at point uniform over the workspace, distance, tilt, azimuth and roll
  uniform in their ranges. Blocks land anywhere in the image, partly outside it or not in it.

Frames: ``world`` is the robot base frame (z up, x away from the robot); camera poses are
``T_world_cam`` with OpenCV axes (x right, y down, z forward). Metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.errors import ValidationError
from cell.core.geometry import look_at, make_transform, rot_z


@dataclass(frozen=True)
class Workspace:
    """The rectangle of the table blocks may lie on (world frame): centre ``centre_xy`` (m),
    half extents ``half_xy`` (m) along world x and y, and the nominal table height ``z`` (m)."""

    centre_xy: tuple[float, float] = (0.60, 0.0)
    half_xy: tuple[float, float] = (0.24, 0.27)
    z: float = 0.06

    def __post_init__(self) -> None:
        if min(self.half_xy) <= 0:
            raise ValidationError("workspace half extents must be positive", field="half_xy")


@dataclass(frozen=True)
class SurveyOptions:
    """The fixed survey: a wide view from ``wide_distance`` (m) over the workspace centre,
    then ``tiles`` = (rows along x, columns along y) closer views from ``tile_distance`` (m)
    over the cells of the workspace. Every view leans ``tilt_deg`` from straight down,
    towards the robot."""

    wide_distance: float = 0.62
    tile_distance: float = 0.46
    tiles: tuple[int, int] = (2, 2)
    tilt_deg: float = 12.0

    def __post_init__(self) -> None:
        if self.wide_distance <= 0 or self.tile_distance <= 0:
            raise ValidationError("survey distances must be positive", field="wide_distance")
        if min(self.tiles) < 0:
            raise ValidationError("tiles must be non-negative", field="tiles")


@dataclass(frozen=True)
class ViewDistribution:
    """Ranges training views are drawn from: ``distance`` camera to look-at point (m),
    ``tilt_deg`` from straight down, ``azimuth_deg`` where the tilt leans (0: towards the
    robot), ``roll_deg`` about the optical axis, ``height`` of the look-at point (m); the
    look-at point's x, y are uniform over the workspace shrunk by ``margin`` (m)."""

    distance: tuple[float, float] = (0.36, 0.64)
    tilt_deg: tuple[float, float] = (0.0, 25.0)
    azimuth_deg: tuple[float, float] = (-40.0, 40.0)
    roll_deg: tuple[float, float] = (-10.0, 10.0)
    height: tuple[float, float] = (0.0, 0.12)
    margin: float = 0.05


def camera_pose(look: np.ndarray, distance: float, tilt: float, azimuth: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """``T_world_cam`` at ``distance`` (m) from ``look`` (world point, m), leaning ``tilt``
    (rad) from straight down towards the robot (−x) turned by ``azimuth`` (rad), rolled by
    ``roll`` (rad); image-down points away from the robot (+x) at zero roll."""
    look = np.asarray(look, dtype=np.float64)
    lean = rot_z(np.pi + azimuth) @ np.array([1.0, 0.0, 0.0])
    u = np.cos(tilt) * np.array([0.0, 0.0, 1.0]) + np.sin(tilt) * lean
    T = look_at(look + distance * u, look, np.array([1.0, 0.0, 0.0]))
    return T @ make_transform(rot_z(roll))


def survey_look_points(workspace: Workspace = Workspace(), options: SurveyOptions = SurveyOptions()) -> list[np.ndarray]:
    """Look-at points of the survey (world, m): the workspace centre, then the tile centres
    ordered by distance from it (ties: −x before +x, −y before +y)."""
    cx, cy = workspace.centre_xy
    hx, hy = workspace.half_xy
    pts = [np.array([cx, cy, workspace.z])]
    rows, cols = options.tiles
    tiles = []
    for i in range(rows):
        for j in range(cols):
            x = cx - hx + (2 * i + 1) * hx / rows
            y = cy - hy + (2 * j + 1) * hy / cols
            tiles.append(np.array([x, y, workspace.z]))
    tiles.sort(key=lambda p: (round(float(np.hypot(p[0] - cx, p[1] - cy)), 6), p[0], p[1]))
    return pts + tiles


def survey_camera_poses(workspace: Workspace = Workspace(), options: SurveyOptions = SurveyOptions()) -> list[np.ndarray]:
    """Camera poses ``T_world_cam`` of the survey, in the order a cell visits them."""
    tilt = np.deg2rad(options.tilt_deg)
    pts = survey_look_points(workspace, options)
    return [camera_pose(p, options.wide_distance if k == 0 else options.tile_distance, tilt)
            for k, p in enumerate(pts)]


def sample_camera_pose(rng: np.random.Generator, workspace: Workspace = Workspace(),
                       dist: ViewDistribution = ViewDistribution()) -> np.ndarray:
    """One ``T_world_cam`` drawn from ``dist`` over ``workspace``, independent of any task."""
    cx, cy = workspace.centre_xy
    hx, hy = (max(h - dist.margin, 0.0) for h in workspace.half_xy)
    look = np.array([rng.uniform(cx - hx, cx + hx), rng.uniform(cy - hy, cy + hy), rng.uniform(*dist.height)])
    return camera_pose(look, float(rng.uniform(*dist.distance)), float(np.deg2rad(rng.uniform(*dist.tilt_deg))),
                       float(np.deg2rad(rng.uniform(*dist.azimuth_deg))), float(np.deg2rad(rng.uniform(*dist.roll_deg))))

"""Rendered scenes with known ground truth for the conformance suites.

:class:`ConformanceScenes` owns a simulated cell: the driver stage of an installed simulation
plugin (default :data:`SIMULATOR`), loaded through the plugin registry, and the oracle its
plugin provides (hook ``cell_make_oracle``). Each
:class:`SceneCase` is one seeded scene: the captured observation, the task and the ground-truth
grounding and poses. Stages that need the oracle (privileged plugins) get it in their context;
:meth:`ConformanceScenes.activate` rebuilds a scene so the oracle's live state matches it.

:meth:`ConformanceScenes.second_view` captures a scene again from another camera pose, reached
as a real cell would reach it: a joint move through the driver's ``execute`` (and its safety
guard) to one of the driver's survey views, the last joint (A7) turned by
:data:`SECOND_VIEW_ROLL_DEG` so the view's orientation differs too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from cell.core.data import GroundingResult, Observation, PoseResult
from cell.core.language import SceneBlock
from cell.core.oracle import SimOracle, Task
from cell.core.stages import Driver


@dataclass(frozen=True)
class SceneCase:
    """One scene: ``seed``, ``observation``, ``task``, true ``grounding`` and ``poses``, and
    the block types of target and base."""

    seed: int
    observation: Observation
    task: Task
    grounding: GroundingResult
    poses: PoseResult
    target_type: str
    base_type: str
    blocks: tuple[SceneBlock, ...] = ()
    """Every block of the scene: id, type, colour and centre in the camera frame (m)."""
    boxes: dict[int, np.ndarray] = field(default_factory=dict)
    """Block id → its visible-pixel box (xyxy px) in ``observation``, for the blocks in view."""

    def well_visible(self, min_area_px: float = 900.0, margin_px: float = 4.0) -> list[int]:
        """Ids of the blocks whose visible box has at least ``min_area_px`` and keeps
        ``margin_px`` from every image edge (not cut by the border)."""
        W, H = self.observation.width, self.observation.height
        out = []
        for bid, (x1, y1, x2, y2) in self.boxes.items():
            if (x2 - x1) * (y2 - y1) >= min_area_px and x1 >= margin_px and y1 >= margin_px \
                    and x2 <= W - margin_px and y2 <= H - margin_px:
                out.append(bid)
        return out


SECOND_VIEW_ROLL_DEG = 45.0
"""Turn (°) of the arm's last joint (A7, about the flange axis the camera looks along) that gives
a second view its own orientation: the image turns by about this much, so an error fixed in the
camera frame (its part across the optical axis) moves by 2·sin(22.5°) ≈ 0.77 of its size in the
world between the two views."""

MAX_VIEW_PROBES = 4
"""Candidate second views actually visited (moved to and captured) per scene before giving up."""

VIEW_EDGE_MARGIN_PX = 20.0
"""Margin (px) from the image border a block's predicted box must keep for a candidate view to
be visited (the capture then decides, with :meth:`SceneCase.well_visible`)."""


def _view_predictor(case: SceneCase, q_first: np.ndarray,
                    joint_names: tuple[str, ...]) -> Callable[[np.ndarray], bool] | None:
    """A test of candidate joint positions (rad): does a camera there see the bounding boxes of
    ``case``'s target and base whole, :data:`VIEW_EDGE_MARGIN_PX` inside the image and in front
    of the camera? The camera pose at ``q`` is the flange pose by forward kinematics times the
    hand-eye transform measured at ``q_first`` (where ``case`` was captured). None when the
    driver's joints are not the project robot's (no prediction: every candidate is visited)."""
    from cell.core.blocks.catalog import get_block
    from cell.core.geometry import invert
    from cell.core.robot import description as desc
    from cell.core.robot.kinematics import frame_pose
    from cell.core.testing._util import robot_model

    model, data = robot_model()
    if tuple(model.names[1:]) != tuple(joint_names):
        return None
    obs = case.observation
    T_world_cam = obs.camera.T_world_cam
    T_flange_cam = invert(frame_pose(model, data, q_first, desc.FLANGE)) @ T_world_cam
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    corners = []
    for T_cam_block, typ in ((case.poses.T_cam_target, case.target_type), (case.poses.T_cam_base, case.base_type)):
        T = T_world_cam @ T_cam_block
        corners.append(signs * get_block(typ).half_extents @ T[:3, :3].T + T[:3, 3])
    K = obs.camera.intrinsics.K
    W, H, m = obs.width, obs.height, VIEW_EDGE_MARGIN_PX

    def shows_both(q: np.ndarray) -> bool:
        T_cam_world = invert(frame_pose(model, data, q, desc.FLANGE) @ T_flange_cam)
        for P in corners:
            c = P @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
            if np.any(c[:, 2] < 0.05):
                return False
            uv = c @ K.T
            u, v = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
            if u.min() < m or v.min() < m or u.max() > W - m or v.max() > H - m:
                return False
        return True

    return shows_both


SCENE_SETTINGS_ENV = "CELL_CONFORMANCE_SCENES"
"""Environment variable with the simulator driver's config for the conformance scenes, as
comma-separated ``key=value`` pairs (``sensor=d435i``); set by ``cell plugins check --conformance
--scenes``."""


def scene_settings_from_env() -> dict[str, Any]:
    """The simulator settings :data:`SCENE_SETTINGS_ENV` names (values read as TOML scalars where
    they parse, else as strings); empty when unset."""
    import os

    raw = os.environ.get(SCENE_SETTINGS_ENV, "").strip()
    out: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in raw.split(","))):
        key, sep, value = part.partition("=")
        if not sep or not key.strip():
            from cell.core.errors import UsageError
            raise UsageError(f"{SCENE_SETTINGS_ENV}: {part!r} is not key=value")
        out[key.strip()] = _scalar(value.strip())
    return out


def _scalar(text: str) -> Any:
    import tomllib
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


SIMULATOR = "pybullet"
"""The simulation plugin the conformance scenes are rendered with by default: any installed
plugin whose driver stage has an oracle (``cell_make_oracle``) listing its blocks and boxes."""


class ConformanceScenes:
    """A simulated cell serving scenes by seed (built lazily, cached)."""

    def __init__(self, seeds: tuple[int, ...] = (101, 102, 103), simulator: str = SIMULATOR,
                 settings: dict[str, Any] | None = None) -> None:
        self.seeds = tuple(seeds)
        self.simulator = simulator
        self.settings = dict(settings or {})
        """Config values of the simulation plugin's driver, e.g. ``{"sensor": "d435i"}`` for the
        depth and colour a RealSense D435i delivers (:func:`scene_settings_from_env`)."""
        self._driver: Driver | None = None
        self._oracle: SimOracle | None = None
        self._cases: dict[int, SceneCase] = {}
        self._active: int | None = None
        self._moved = False
        """True when the arm has left the live scene's capture view (a second view)."""
        self._second: dict[int, np.ndarray | None] = {}
        """Seed → joint positions (rad) of its second view, None where no candidate showed both."""

    def _ensure(self) -> None:
        if self._driver is None:
            from cell.core.discovery import CellPlugins
            from cell.core.errors import PluginError

            plugins = CellPlugins()
            plugins.load([self.simulator])
            drivers = [e for e in plugins.registry.by_plugin(self.simulator) if e.stage == "driver"]
            if not drivers:
                raise PluginError(f"simulation plugin {self.simulator!r} provides no driver stage",
                                  plugin=self.simulator, stage="driver")
            cfg = None
            if self.settings:
                from cell.core.config import build_config
                cfg = build_config(drivers[0].config_cls, dict(self.settings), self.simulator)
            driver = drivers[0].create(cfg)
            if not isinstance(driver, Driver):
                raise PluginError(f"simulation plugin {self.simulator!r}: its driver stage is not a Driver",
                                  plugin=self.simulator, stage="driver")
            driver.setup()
            oracle = plugins.hook.cell_make_oracle(driver=driver)
            if oracle is None:
                driver.close()
                raise PluginError(f"simulation plugin {self.simulator!r} provides no oracle for its driver",
                                  plugin=self.simulator, stage="driver")
            self._driver, self._oracle = driver, oracle

    @property
    def oracle(self) -> SimOracle:
        """The oracle of the cell (for privileged stages' contexts)."""
        self._ensure()
        assert self._oracle is not None
        return self._oracle

    @property
    def driver(self) -> Driver:
        """The simulated driver serving the scenes."""
        self._ensure()
        assert self._driver is not None
        return self._driver

    def activate(self, seed: int) -> SceneCase:
        """Build scene ``seed`` (if it is not the live one, or the arm has left its capture view
        for a :meth:`second_view`) and return its case."""
        oracle, driver = self.oracle, self.driver
        if self._active != seed or self._moved:
            self._moved = False
            task = oracle.reset(seed)
            obs = driver.capture()
            if seed not in self._cases:
                blocks = oracle.scene_blocks(obs.camera.T_world_cam)
                types = {b.id: b.type for b in blocks}
                self._cases[seed] = SceneCase(seed, obs, task, oracle.true_grounding((obs.width, obs.height)),
                                              oracle.true_poses(), types[task.target_id],
                                              types[task.base_id], blocks,
                                              {k: np.asarray(v, float) for k, v in oracle.visible_boxes().items()})
            self._active = seed
        return self._cases[seed]

    def case_of(self, observation: Observation) -> SceneCase | None:
        """The cached case whose capture (first view) is ``observation`` (the same object), or None."""
        return next((c for c in self._cases.values() if c.observation is observation), None)

    def second_view(self, seed: int) -> SceneCase | None:
        """Scene ``seed`` captured from a second camera pose in which target and base are both
        well visible (:meth:`SceneCase.well_visible`), with its own true grounding, poses and
        boxes; None when no candidate view shows both. The oracle's live state is that view's
        until the next :meth:`activate` (which rebuilds the scene and its first view).

        Candidates, in order of preference: each survey view other than the capture view with
        A7 turned by ±:data:`SECOND_VIEW_ROLL_DEG` (position and orientation differ), the
        capture view turned likewise (orientation differs), the other survey views unturned
        (position differs). Candidates predicted (forward kinematics of the robot model, the
        hand-eye transform taken from the capture) to cut a block with the image border are
        not visited; at most :data:`MAX_VIEW_PROBES` are. The choice is cached per seed."""
        case = self.activate(seed)
        if seed not in self._second:
            found = self._choose_second_view(case)
            self._second[seed] = None if found is None else found[0]
            return None if found is None else found[1]
        q = self._second[seed]
        if q is None:
            return None
        self._move_to(q)
        return self._capture_case(case)  # the same move from the same rebuilt scene: the same view

    def _move_to(self, q: np.ndarray) -> None:
        from cell.core.robot.moves import joint_move

        driver = self.driver
        q_now = np.asarray(driver.joint_state().q, dtype=np.float64)
        if float(np.max(np.abs(q_now - q))) > 1e-4:
            self._moved = True
            driver.execute(joint_move(q_now, q, driver.joint_limits, velocity_scale=0.5, acceleration_scale=0.5))

    def _capture_case(self, first: SceneCase) -> SceneCase | None:
        """A case of the live scene ``first`` from a new capture at the arm's current pose, or
        None when target and base are not both well visible in it."""
        oracle = self.oracle
        obs = self.driver.capture()
        boxes = {k: np.asarray(v, float) for k, v in oracle.visible_boxes().items()}
        shown = SceneCase(first.seed, obs, first.task, first.grounding, first.poses, first.target_type,
                          first.base_type, boxes=boxes).well_visible()
        if first.task.target_id not in shown or first.task.base_id not in shown:
            return None
        return SceneCase(first.seed, obs, first.task, oracle.true_grounding((obs.width, obs.height)),
                         oracle.true_poses(), first.target_type, first.base_type,
                         oracle.scene_blocks(obs.camera.T_world_cam), boxes)

    def _candidate_views(self, case: SceneCase) -> list[np.ndarray]:
        """Joint positions (rad) of the candidate second views of ``case``, best first (see
        :meth:`second_view`)."""
        driver = self.driver
        lim = driver.joint_limits
        q_first = np.asarray(driver.joint_state().q, dtype=np.float64)
        views = [np.asarray(q, dtype=np.float64) for q in driver.survey_views()]
        views = [q for q in views if q.shape == q_first.shape and np.all(np.isfinite(q))]
        others = [q for q in views if float(np.max(np.abs(q - q_first))) > 1e-2]
        roll = np.deg2rad(SECOND_VIEW_ROLL_DEG)
        out: list[np.ndarray] = []
        for base, turns in ((others, (roll, -roll)), ([q_first], (roll, -roll)), (others, (0.0,))):
            for q in base:
                for d in turns:
                    c = q.copy()
                    c[-1] += d
                    if np.all(c > lim.lower + 0.05) and np.all(c < lim.upper - 0.05):
                        out.append(c)
        predict = _view_predictor(case, q_first, lim.names)
        if predict is not None:
            out = [q for q in out if predict(q)]
        return out[:MAX_VIEW_PROBES]

    def _choose_second_view(self, case: SceneCase) -> tuple[np.ndarray, SceneCase] | None:
        for q in self._candidate_views(case):
            self._move_to(q)
            other = self._capture_case(case)
            if other is not None:
                return q, other
        return None

    def cases(self):  # type: ignore[no-untyped-def]
        """Iterate over every scene, activating each just before it is yielded, so the
        oracle's live state is the yielded scene's while the caller uses it."""
        for s in self.seeds:
            yield self.activate(s)

    def first(self) -> SceneCase:
        """The first scene, activated."""
        return self.activate(self.seeds[0])

    def close(self) -> None:
        """Shut the simulated cell down."""
        if self._driver is not None:
            self._driver.close()
            self._driver = None

"""Survey views: the camera of an episode and of generated data is placed without the task, the
survey covers the workspace, and an episode moves (through the guard) to the next survey view
when the grounder finds nothing."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.data import GroundingResult, Observation
from cell.core.errors import AmbiguousReference, NothingGrounded
from cell.core.geometry import invert
from cell.core.orchestrator import Orchestrator, Pipeline
from cell.core.stages import Grounder
from cell.core.survey import (SurveyOptions, ViewDistribution, Workspace, sample_camera_pose, survey_camera_poses,
                              survey_look_points)
from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480 as K


def _in_image(T_world_cam: np.ndarray, p_world: np.ndarray) -> bool:
    p = invert(T_world_cam) @ np.append(p_world, 1.0)
    if p[2] <= 0:
        return False
    u, v = K.fx * p[0] / p[2] + K.cx, K.fy * p[1] / p[2] + K.cy
    return 0 <= u < K.width and 0 <= v < K.height


def test_survey_views_share_one_orientation_and_cover_the_workspace():
    ws = Workspace()
    poses = survey_camera_poses(ws)
    assert len(poses) == 5
    for T in poses[1:]:
        np.testing.assert_allclose(T[:3, :3], poses[0][:3, :3], atol=1e-12)
    # the wide view looks at the workspace centre; the tiles nearest-first
    c = np.array([*ws.centre_xy, ws.z])
    assert np.allclose(survey_look_points(ws)[0], c)
    hx, hy = ws.half_xy
    missed = [(x, y) for x in np.linspace(-hx, hx, 11) for y in np.linspace(-hy, hy, 11)
              if not any(_in_image(T, c + [x, y, 0.0]) for T in poses)]
    assert missed == []
    # the wide view alone does not see the corners: the tiles are needed
    assert not all(_in_image(poses[0], c + [sx * hx, sy * hy, 0.0]) for sx in (-1, 1) for sy in (-1, 1))


def test_survey_options_are_checked():
    with pytest.raises(Exception, match="positive"):
        SurveyOptions(wide_distance=0.0)
    with pytest.raises(Exception, match="positive"):
        Workspace(half_xy=(0.0, 0.2))
    assert len(survey_camera_poses(options=SurveyOptions(tiles=(0, 0)))) == 1


def test_sampled_views_spread_over_the_workspace_whatever_the_task():
    ws = Workspace()
    rng = np.random.default_rng(0)
    c = np.array([*ws.centre_xy, ws.z])
    looks, seen = [], 0
    for _ in range(400):
        T = sample_camera_pose(rng, ws, ViewDistribution())
        z = T[:3, 2]
        t = (ws.z - T[2, 3]) / z[2]  # where the optical axis meets the table height
        looks.append((T[:3, 3] + t * z)[:2])
        seen += _in_image(T, c)
    looks = np.array(looks)
    # look-at points fill the workspace, not one spot; the workspace centre is often out of view
    assert np.ptp(looks[:, 0]) > 0.3 and np.ptp(looks[:, 1]) > 0.35
    assert 0.2 < seen / 400 < 0.9


@pytest.fixture(scope="module")
def world():
    from cell.plugins.hardware.pybullet.world import PyBulletWorld
    w = PyBulletWorld(intrinsics=K)
    yield w
    w.close()


def test_episode_camera_is_the_same_for_every_task(world):
    poses, offsets = [], []
    for seed in range(6):
        world.reset(seed)
        T = world.robot.camera_pose()
        poses.append(T)
        spec = world.scene.spec
        mid = 0.5 * (world.scene.T_world_block(world.client, spec.target_id)[:3, 3]
                     + world.scene.T_world_block(world.client, spec.base_id)[:3, 3])
        p = invert(T) @ np.append(mid, 1.0)
        offsets.append(np.hypot(K.fx * p[0] / p[2], K.fy * p[1] / p[2]))
    for T in poses[1:]:
        np.testing.assert_allclose(T, poses[0], atol=1e-9)
    assert np.median(offsets) > 20.0  # the answer is not put in the middle of the image


def test_training_views_are_drawn_per_image_and_show_both_referents(world):
    """Target and base show MIN_VISIBLE_PX pixels and MIN_VISIBLE_FRACTION of themselves (the
    fraction from the datasets' own annotation, BOP's visib_fract)."""
    from cell.core.datagen.annotate import instance_gt
    from cell.plugins.hardware.pybullet.world import MIN_VISIBLE_FRACTION, MIN_VISIBLE_PX
    poses = []
    for seed in (0, 1, 2, 3, 21, 26):  # 21 and 26: without the fraction rule a referent shows under 10 % of itself
        st = world.reset(seed, view_rng=np.random.default_rng(seed))
        seg = world.last_render.segmentation
        spec = world.scene.spec
        T_cam_world = invert(world.robot.camera_pose())
        for bid in (spec.target_id, spec.base_id):
            assert np.count_nonzero(seg == world.scene.bodies[bid]) >= MIN_VISIBLE_PX
            gt = instance_gt(bid, spec.block(bid).type, spec.block(bid).color,
                             T_cam_world @ world.scene.T_world_block(world.client, bid), seg,
                             world.last_render.depth, world.scene.bodies[bid], world.intrinsics.K)
            assert gt.visib_fract >= MIN_VISIBLE_FRACTION
        np.testing.assert_allclose(st.T_world_cam, world.robot.camera_pose(), atol=1e-9)
        poses.append(st.T_world_cam[:3, 3])
    assert min(np.linalg.norm(a - b) for i, a in enumerate(poses) for b in poses[i + 1:]) > 1e-3


def test_training_captions_name_only_blocks_the_picture_shows(world):
    """The anchor of every spatial relation in a training image's caption is a block the image
    shows recognisably (a caption describes its picture): read back from the caption's text, it
    shows MIN_VISIBLE_PX pixels and MIN_VISIBLE_FRACTION of itself by the datasets' own annotation."""
    from cell.core.datagen.annotate import instance_gt
    from cell.core.language import SceneBlock
    from cell.core.language.parsing import parse_expression
    from cell.core.language.referring import resolve
    from cell.plugins.hardware.pybullet.world import MIN_VISIBLE_FRACTION, MIN_VISIBLE_PX

    relations = 0
    for seed in (*range(12), 14, 74):  # 14 and 74: without the rule their captions anchor on a block out of view
        st = world.reset(100 + seed, view_rng=np.random.default_rng(seed))
        seg, depth = world.last_render.segmentation, world.last_render.depth
        T_cam_world = invert(world.robot.camera_pose())
        blocks = [SceneBlock(b.id, b.type, b.color, (T_cam_world @ world.scene.T_world_block(world.client, b.id))[:3, 3])
                  for b in world.scene.spec.blocks]
        t = st.task
        for s, e in (t.target_span, t.base_span):
            rel = parse_expression(t.instruction[s:e]).relation
            if rel is None:
                continue
            relations += 1
            for bid in resolve(rel.anchor, blocks):
                b = world.scene.spec.block(bid)
                gt = instance_gt(bid, b.type, b.color, T_cam_world @ world.scene.T_world_block(world.client, bid),
                                 seg, depth, world.scene.bodies[bid], world.intrinsics.K)
                assert gt.px_count_visib >= MIN_VISIBLE_PX and gt.visib_fract >= MIN_VISIBLE_FRACTION
    assert relations >= 2


class _BlindUntil(Grounder):
    """A grounder double that finds nothing until it has been asked ``n`` times, then returns the
    oracle's boxes; it records the camera pose of every observation. ``ambiguous``: instead of
    finding nothing it refuses as ambiguous between two candidates, one of them at ``box``."""

    def __init__(self, oracle, n: int, ambiguous: tuple | None = None) -> None:  # type: ignore[no-untyped-def]
        super().__init__()
        self.oracle, self.n, self.poses, self.ambiguous = oracle, n, [], ambiguous

    def ground(self, observation: Observation, instruction: str) -> GroundingResult:
        self.poses.append(np.array(observation.camera.T_world_cam))
        if len(self.poses) <= self.n:
            if self.ambiguous is not None:
                raise AmbiguousReference("the base phrase 'the tab' fits 2 blocks", role="base",
                                         candidates=[((100.0, 100.0, 150.0, 140.0), 0.8), (self.ambiguous, 0.7)])
            raise NothingGrounded("no block in view matches the target phrase")
        return self.oracle.true_grounding((observation.width, observation.height))


def _pipeline(n_blind: int, views=None, ambiguous=None):  # type: ignore[no-untyped-def]
    from cell.plugins.hardware.pybullet.driver import PyBulletDriver
    from cell.plugins.hardware.pybullet.oracle import PyBulletOracle
    from cell.plugins.motion.pinocchio.plugin import PinocchioGraspPlanner, PinocchioMotionPlanner
    from cell.plugins.pose.oracle import OraclePose

    class Driver(PyBulletDriver):
        def survey_views(self):  # type: ignore[no-untyped-def]
            return super().survey_views() if views is None else views(super().survey_views())

    d = Driver()
    oracle = PyBulletOracle(d)
    g = _BlindUntil(oracle, n_blind, ambiguous)
    stages = {"driver": d, "grounding": g, "pose": OraclePose(), "grasp": PinocchioGraspPlanner(),
              "motion": PinocchioMotionPlanner()}
    names = {"driver": "pybullet", "grounding": "blind", "pose": "oracle-pose", "grasp": "pinocchio",
             "motion": "pinocchio"}
    return Pipeline(stages, names, oracle=oracle), g


def test_episode_moves_to_the_next_survey_view_when_nothing_is_found():
    pipe, g = _pipeline(2)
    with Orchestrator(pipe) as orch:
        res = orch.run_episode(seed=3)
        views = pipe.driver.survey_views()
    assert res.success, res.error
    assert res.extra["survey_view"] == 2
    steps = [r.step for r in res.stages]
    assert steps[:6] == ["capture", "grounding", "survey", "capture", "grounding", "survey"]
    assert [r.ok for r in res.stages[:5]] == [True, False, True, True, False]
    assert len(g.poses) == 3
    # each capture came from the survey view it was moved to (the arm really went there)
    assert np.linalg.norm(g.poses[2][:3, 3] - g.poses[0][:3, 3]) > 0.05
    assert res.to_json()["stages"]["grounding"]["runs"] == 3
    assert len(views) == 5


def test_episode_refuses_after_the_last_survey_view():
    pipe, g = _pipeline(99)
    with Orchestrator(pipe) as orch:
        res = orch.run_episode(seed=3)
    assert not res.success and res.failure_stage == "grounding" and res.error_type == "NothingGrounded"
    assert "all 5 survey views" in res.error
    assert len(g.poses) == 5


def test_a_survey_view_outside_the_limits_is_refused_by_the_guard_as_data():
    def bad(views):  # type: ignore[no-untyped-def]
        far = views[1].copy()
        far[3] = 2.2  # beyond A4's ±2.094 rad
        return [views[0], far]

    pipe, g = _pipeline(1, views=bad)
    with Orchestrator(pipe) as orch:
        res = orch.run_episode(seed=3)
    assert not res.success and res.failure_stage == "survey"
    assert res.error_type == "SafetyViolation"
    assert len(g.poses) == 1


def test_an_ambiguity_among_blocks_the_border_cuts_is_looked_at_again():
    """Two candidates, one cut by the image's bottom edge: the next survey view may show it
    whole, so the episode moves on; when no view settles it, the first refusal is reported."""
    pipe, g = _pipeline(1, ambiguous=(500.0, 440.0, 560.0, 480.0))
    with Orchestrator(pipe) as orch:
        res = orch.run_episode(seed=3)
    assert res.success, res.error
    assert res.extra["survey_view"] == 1 and len(g.poses) == 2
    pipe, g = _pipeline(99, ambiguous=(500.0, 440.0, 560.0, 480.0))
    with Orchestrator(pipe) as orch:
        res = orch.run_episode(seed=3)
    assert not res.success and res.error_type == "AmbiguousReference" and len(g.poses) == 5


def test_an_ambiguity_between_whole_blocks_is_final():
    pipe, g = _pipeline(1, ambiguous=(300.0, 200.0, 360.0, 250.0))
    with Orchestrator(pipe) as orch:
        res = orch.run_episode(seed=3)
    assert not res.success and res.failure_stage == "grounding" and res.error_type == "AmbiguousReference"
    assert len(g.poses) == 1

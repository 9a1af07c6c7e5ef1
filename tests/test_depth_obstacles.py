"""What else stands on the table: obstacle boxes from a real (PyBullet) depth capture, and the
grasp planner refusing a final approach that runs into one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cell.core.geometry import make_transform
from cell.plugins.motion.pinocchio.obstacles import depth_obstacles
from cell.plugins.motion.pinocchio.shapes import Box, Plane, block_boxes


@pytest.fixture(scope="module", params=["ideal", "d435i"])
def capture(request):
    from cell.core.stages import StageContext
    from cell.plugins.hardware.pybullet.driver import PyBulletConfig, PyBulletDriver
    from cell.plugins.hardware.pybullet.oracle import PyBulletOracle

    drv = PyBulletDriver(PyBulletConfig(sensor=request.param))
    drv.setup(StageContext(plugin="pybullet"))
    oracle = PyBulletOracle(drv)
    out = []
    for seed in (0, 7, 20, 58):
        task = oracle.reset(seed)
        obs = drv.capture()
        w = drv.world
        sc = w.scene
        poses = {b: sc.T_world_block(w.client, b) for b in sc.bodies}
        out.append((obs, task, {b: (sc.block_specs[b], poses[b]) for b in sc.bodies}, oracle.visible_boxes()))
    yield out
    drv.close()


def test_every_other_visible_block_becomes_an_obstacle_and_the_known_ones_do_not(capture) -> None:
    found = 0
    for obs, task, blocks, visible in capture:
        known_ids = (task.target_id, task.base_id)
        known = [b for i in known_ids for b in block_boxes(blocks[i][0], blocks[i][1], str(i))]
        centres = [blocks[i][1][:3, 3] for i in known_ids]
        supports = [(T[:3, 3], Plane(point=T[:3, 3] - T[:3, 2] * spec.half_extents[2], normal=T[:3, 2]))
                    for spec, T in (blocks[i] for i in known_ids)]
        boxes = depth_obstacles(obs.depth, obs.camera.intrinsics.K, obs.camera.T_world_cam, known, supports)

        def inside(p: np.ndarray, margin: float = 0.006) -> list[str]:
            return [b.name for b in boxes if np.all(np.abs((p - b.T[:3, 3]) @ b.T[:3, :3]) <= b.half + margin)]

        for i in known_ids:
            assert not inside(blocks[i][1][:3, 3], 0.0), f"a known block (id {i}) was taken for an obstacle"
        for i, (spec, T) in blocks.items():
            if i in known_ids or i not in visible:
                continue
            near = min(np.linalg.norm((T[:3, 3] - c)[:2]) for c in centres)
            box = visible[i]
            whole = box[0] > 2 and box[1] > 2 and box[2] < obs.width - 2 and box[3] < obs.height - 2
            if near < 0.15 and whole:
                assert inside(T[:3, 3]), f"block {i} ({spec.type}) {near * 1000:.0f} mm away is not an obstacle"
                found += 1
        for b in boxes:  # boxes stand on the table and are block-sized, not the whole table
            assert 0.004 <= b.half[2] <= 0.06 and max(b.half[:2]) < 0.1, (b.name, b.half)
    assert found >= 2
    assert depth_obstacles(None, np.eye(3), np.eye(4), [], []) == []


def test_a_final_approach_through_a_seen_block_is_obstructed() -> None:
    from test_pinocchio_grasp import on_table, request

    from cell.core.geometry import invert
    from cell.plugins.motion.pinocchio.config import PinocchioConfig
    from cell.plugins.motion.pinocchio.grasp import approach_obstructed
    from cell.plugins.motion.pinocchio.plugin import PinocchioGraspPlanner
    from cell.plugins.motion.pinocchio.scene import estimate_scene

    planner = PinocchioGraspPlanner()
    planner.setup()
    Tt, Tb = on_table(0.5, -0.12, "cube", 0.0), on_table(0.6, 0.1, "cube", 0.0)
    req = request(Tt, Tb, Tb @ make_transform(t=[0, 0, 0.04]), target="cube", base="cube", action="stack")
    grasp = planner.plan_grasp(req)
    scene = estimate_scene(req)
    chk = planner.planning.grasps.checker(scene)
    T_tcp_target = invert(grasp.T_target_tcp)
    cfg = PinocchioConfig()
    assert approach_obstructed(chk, grasp.T_world_tcp_place, T_tcp_target, 0.04, 0.0, scene, cfg) is None
    # a block standing in the way, 5 cm above the base where the hand comes down
    T_obs = make_transform(t=grasp.T_world_tcp_place[:3, 3] + [0.0, 0.0, 0.05])
    blocked = dataclasses.replace(scene, obstacles=(Box(T_obs, np.array([0.02, 0.02, 0.02]), "seen[0]"),))
    assert "seen[0]" in (approach_obstructed(chk, grasp.T_world_tcp_place, T_tcp_target, 0.04, 0.0, blocked, cfg) or "")
    # and the planner picks no grasp that comes down through it
    far = dataclasses.replace(scene, obstacles=(Box(make_transform(t=[0.2, -0.5, 0.05]), np.full(3, 0.02), "seen[0]"),))
    assert approach_obstructed(chk, grasp.T_world_tcp_place, T_tcp_target, 0.04, 0.0, far, cfg) is None


def test_the_ground_is_the_support_under_the_block_even_where_the_floor_outnumbers_it() -> None:
    from cell.plugins.motion.pinocchio.obstacles import local_ground

    rng = np.random.default_rng(3)
    tilt = np.radians(7.0)
    n_table = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    anchor = np.array([0.6, 0.0, 0.004])  # a block's bottom, near where the sloping support meets the floor
    table = rng.uniform([-0.2, -0.2], [0.0, 0.2], (4000, 2))  # fewer support points than floor points
    table = np.c_[table, np.zeros(len(table))]
    table = anchor + table - np.outer(table @ n_table, n_table)
    floor = np.c_[rng.uniform([0.6, -0.2], [0.8, 0.2], (8000, 2)), np.zeros(8000)]
    W = np.vstack([table, floor]) + rng.normal(0, 0.0005, (12000, 3))
    prior = Plane(point=anchor, normal=np.array([np.sin(tilt + 0.04), 0.0, np.cos(tilt + 0.04)]))  # 2° off
    ground = local_ground(W, prior)
    assert len(ground) == 2
    assert np.degrees(np.arccos(ground[0].normal @ n_table)) < 0.5  # the support first, its own tilt
    assert abs(ground[1].normal[2]) > 0.999  # and the floor
    h = np.min([g.height(W) for g in ground], axis=0)
    assert np.percentile(h, 99.5) < 0.003  # no ground point stands out (some are below the support's edge)
    block_top = anchor + n_table * 0.04
    assert min(g.height(block_top[None])[0] for g in ground) > 0.03  # and a block on it stands out


def test_flying_pixels_are_the_mixed_ones_on_a_step_not_the_surfaces_edges() -> None:
    from cell.plugins.motion.pinocchio.obstacles import flying_pixels

    z = np.full((20, 20), 0.70)
    z[:, :10] = 0.65  # a 50 mm step between columns 9 and 10
    z[5, 10] = 0.675  # a pixel halfway along the ray
    z[6, 10] = 0.701  # one on the far side, within noise of it
    z[7, 3] = 0.0  # a hole takes no part
    fly = flying_pixels(z, 0.01)
    assert fly[5, 10] and fly.sum() == 1


def test_a_block_seen_behind_the_lane_shortens_the_last_slide_of_a_side_placement() -> None:
    from test_pinocchio_grasp import on_table, request

    from cell.plugins.motion.pinocchio.config import PinocchioConfig
    from cell.plugins.motion.pinocchio.grasp import clear_lane
    from cell.plugins.motion.pinocchio.plugin import PinocchioGraspPlanner
    from cell.plugins.motion.pinocchio.scene import estimate_scene

    planner = PinocchioGraspPlanner()
    planner.setup()
    cfg = PinocchioConfig()
    Tb = on_table(0.6, 0.05, "cube", 0.0)
    Ta = Tb @ make_transform(t=[0.0, 0.04, 0.0])  # left of the base, touching it
    req = request(on_table(0.5, -0.15, "cube", 0.0), Tb, Ta, target="cube", base="cube", action="left")
    grasp = planner.plan_grasp(req)
    scene = estimate_scene(req)
    T_tcp_target = np.linalg.inv(grasp.T_target_tcp)
    behind = Ta[:3, 3] - scene.approach * (0.02 + 0.02 + 0.010)  # a cube 10 mm behind the released target
    seen = dataclasses.replace(scene, obstacles=(Box(make_transform(t=behind), np.full(3, 0.02), "seen[0]"),))
    chk = planner.planning.grasps.checker(seen)
    hit, lane = clear_lane(chk, grasp.T_world_tcp_place, T_tcp_target, 0.04, 0.0, seen, cfg)
    assert hit is None and lane < cfg.side_preplace_offset
    far = dataclasses.replace(scene, obstacles=(Box(make_transform(t=[0.2, -0.5, 0.05]), np.full(3, 0.02), "seen[0]"),))
    assert clear_lane(planner.planning.grasps.checker(far), grasp.T_world_tcp_place, T_tcp_target, 0.04, 0.0, far,
                      cfg) == (None, cfg.side_preplace_offset)


def test_the_grasp_and_motion_stages_share_one_scene_estimate_per_request() -> None:
    from test_pinocchio_grasp import on_table, request

    from cell.plugins.motion.pinocchio import scene as scene_mod

    Tt, Tb = on_table(0.5, -0.12, "cube", 0.0), on_table(0.6, 0.1, "cube", 0.0)
    req = request(Tt, Tb, Tb @ make_transform(t=[0, 0, 0.04]), target="cube", base="cube", action="stack")
    first = scene_mod.estimate_scene(req)
    assert scene_mod.estimate_scene(req) is first  # the same request: built once
    other = dataclasses.replace(req)  # an equal but new request is estimated afresh
    again = scene_mod.estimate_scene(other)
    assert again is not first
    np.testing.assert_array_equal(again.T_world_base, first.T_world_base)
    assert scene_mod.estimate_scene(req) is not first  # only the last request is kept

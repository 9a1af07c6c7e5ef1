"""Grasp planning and bad input: geometry filters, typed errors (real Pinocchio / pink)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cell.core.blocks.catalog import Box as PrimBox
from cell.core.blocks.catalog import get_block
from cell.core.data import Camera, CameraIntrinsics, GraspRequest, GroundedPhrase, GroundingResult, Observation, \
    PoseResult
from cell.core.errors import IKInfeasible, NoGraspFound
from cell.core.geometry import invert, make_transform, rot_z
from cell.core.robot import gripper as g
from cell.plugins.motion.pinocchio.shapes import Box, Plane, boxes_overlap, box_plane_distance
from cell.plugins.motion.pinocchio.config import PinocchioConfig
from cell.plugins.motion.pinocchio.grasp import candidates
from cell.plugins.motion.pinocchio.plugin import PinocchioGraspPlanner
from cell.plugins.motion.pinocchio.scene import estimate_scene

T_WORLD_CAM = make_transform(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]), [0.55, 0.0, 0.55])


NOUNS = {"slot_block": "block with the slot", "hole_block": "block with the hole"}


def request(T_world_target: np.ndarray, T_world_base: np.ndarray, T_world_assembly: np.ndarray, *,
            target: str = "cube", base: str = "cube", action: str = "stack") -> GraspRequest:
    K = CameraIntrinsics(610, 610, 320, 240, 640, 480)
    obs = Observation(rgb=np.zeros((480, 640, 3), np.uint8), camera=Camera(K, T_WORLD_CAM))
    target, base = NOUNS.get(target, target), NOUNS.get(base, base)
    text = f"put the red {target} on the blue {base}"
    gr = GroundingResult(GroundedPhrase(np.array([10, 10, 50, 50.0]), 1.0, f"the red {target}"),
                         GroundedPhrase(np.array([60, 60, 90, 90.0]), 1.0, f"the blue {base}"), (640, 480), text, action)
    Tc = invert(T_WORLD_CAM)
    return GraspRequest(obs, gr, PoseResult(Tc @ T_world_target, Tc @ T_world_base, Tc @ T_world_assembly))


def on_table(x: float, y: float, type_: str, yaw: float = 0.0, z0: float = 0.05) -> np.ndarray:
    return make_transform(rot_z(yaw), [x, y, z0 + get_block(type_).half_extents[2]])


@pytest.fixture(scope="module")
def planner() -> PinocchioGraspPlanner:
    p = PinocchioGraspPlanner()
    p.setup()
    return p


def test_stack_grasp_is_top_down_and_consistent(planner: PinocchioGraspPlanner) -> None:
    Tt, Tb = on_table(0.55, -0.12, "cube", 0.4), on_table(0.6, 0.1, "cube", -0.3)
    Ta = Tb @ make_transform(t=[0, 0, 0.04])
    grasp = planner.plan_grasp(request(Tt, Tb, Ta))
    assert grasp.T_world_tcp_grasp[2, 2] < -0.9  # approach down
    assert np.allclose(Ta @ grasp.T_target_tcp, grasp.T_world_tcp_place, atol=1e-9)
    assert 0.04 < grasp.width <= g.STROKE
    # finger tips above the table
    assert grasp.T_world_tcp_grasp[2, 3] - g.PAD_SIZE[2] / 2 > 0.05


def test_grasp_of_thin_bar_keeps_tips_off_the_table(planner: PinocchioGraspPlanner) -> None:
    Tt, Tb = on_table(0.5, -0.1, "bar", 1.0), on_table(0.62, 0.08, "cube")
    grasp = planner.plan_grasp(request(Tt, Tb, Tb @ make_transform(t=[0, 0, 0.03]), target="bar"))
    tips = grasp.T_world_tcp_grasp[:3, 3] + grasp.T_world_tcp_grasp[:3, 2] * g.PAD_SIZE[2] / 2
    assert tips[2] >= 0.05 + 0.005


def test_target_outside_workspace_is_ik_infeasible(planner: PinocchioGraspPlanner) -> None:
    Tt, Tb = on_table(1.6, 0.0, "cube"), on_table(0.6, 0.1, "cube")
    with pytest.raises(IKInfeasible) as ei:
        planner.plan_grasp(request(Tt, Tb, Tb @ make_transform(t=[0, 0, 0.04])))
    assert ei.value.T_world_tcp is not None


def test_assembly_pose_in_collision_is_rejected(planner: PinocchioGraspPlanner) -> None:
    Tt, Tb = on_table(0.55, -0.12, "cube"), on_table(0.6, 0.1, "cube")
    with pytest.raises(NoGraspFound, match="assembly pose is in collision"):
        planner.plan_grasp(request(Tt, Tb, Tb))


def test_block_wider_than_the_stroke_has_no_grasp() -> None:
    bar = get_block("bar")
    big = dataclasses.replace(bar, size=(0.20, 0.16, 0.03), primitives=(PrimBox(np.array([0.20, 0.16, 0.03]), np.eye(4)),))
    Tt, Tb = on_table(0.55, -0.12, "cube"), on_table(0.6, 0.1, "cube")
    scene = estimate_scene(request(Tt, Tb, Tb @ make_transform(t=[0, 0, 0.04])))
    scene = dataclasses.replace(scene, target=big)
    cands, why = candidates(scene, PinocchioConfig())
    assert [c for c in cands if c.kind == "top"] == []
    assert any("stroke" in w for w in why)


def test_the_type_the_grounding_read_beats_the_phrase_noun(planner: PinocchioGraspPlanner) -> None:
    """"Orange peg into the hole of the purple box": the grounder reads a block with a hole, while
    "box" alone is a cube's noun; the planner must check the assembly against the hole block (a
    peg on the hole's floor), not against a solid cube it would sit 30 mm inside."""
    Tb = on_table(0.6, 0.0, "hole_block")
    Ta = Tb @ make_transform(t=[0.0, 0.0, 0.015])
    req = request(on_table(0.5, -0.15, "peg"), Tb, Ta, target="peg", base="box", action="insert")
    gr = req.grounding
    read = dataclasses.replace(gr, base=dataclasses.replace(gr.base, block_type="hole_block"))
    scene = estimate_scene(dataclasses.replace(req, grounding=read))
    assert scene.base.type == "hole_block" and scene.type_source["base"] == "grounding"
    planner.planning.grasps.check_assembly_pose(scene)  # the peg stands in the hole: no collision
    cube = estimate_scene(req)  # no type read: the phrase's noun, a cube the peg would sit inside
    assert cube.base.type == "cube" and cube.type_source["base"] == "phrase"
    with pytest.raises(NoGraspFound, match="assembly pose is in collision"):
        planner.planning.grasps.check_assembly_pose(cube)


def test_side_action_approach_points_at_the_base() -> None:
    Tb = on_table(0.6, 0.0, "cube")
    Ta = Tb @ make_transform(t=[0.0, -0.0403, 0.0])
    scene = estimate_scene(request(on_table(0.5, -0.15, "cube"), Tb, Ta, action="right"))
    assert np.allclose(scene.approach, [0, 1, 0], atol=1e-6)
    assert scene.side


def test_box_primitives() -> None:
    a = Box(np.eye(4), np.full(3, 0.02))
    assert boxes_overlap(a, Box(make_transform(t=[0.039, 0, 0]), np.full(3, 0.02)))
    assert not boxes_overlap(a, Box(make_transform(rot_z(0.7), [0.05, 0, 0]), np.full(3, 0.02)))
    round_ = Box(make_transform(t=[0.0, 0, 0]), np.array([0.02, 0.02, 0.02]), round=True)
    corner = Box(make_transform(t=[0.0195, 0.0195, 0]), np.full(3, 0.001))
    assert not boxes_overlap(corner, round_)  # the corner of the bounding box is outside the cylinder
    plane = Plane(np.zeros(3), np.array([0, 0, 1.0]))
    assert box_plane_distance(Box(make_transform(t=[0, 0, 0.03]), np.full(3, 0.02)), plane) == pytest.approx(0.01)


def test_a_tongue_for_the_slot_is_closed_across_its_thickness(planner: PinocchioGraspPlanner) -> None:
    """combine: the pads close across the tongue's 10 mm (block x), so they centre it and square
    its yaw before the 1 mm-a-side fit, whichever yaw it lies at."""
    from cell.plugins.motion.pinocchio.grasp import fits_across_tight_axis

    for yaw_t, yaw_b in ((0.3, -0.2), (1.4, 0.5), (-0.8, 1.1)):
        Tt, Tb = on_table(0.5, -0.12, "tongue", yaw_t), on_table(0.6, 0.1, "slot_block", yaw_b)
        Ta = Tb @ make_transform(t=[0, 0, 0.020])  # standing on the slot floor, 5 mm below the base centre
        req = request(Tt, Tb, Ta, target="tongue", base="slot_block", action="combine")
        grasp = planner.plan_grasp(req)
        closing_in_block = invert(Tt)[:3, :3] @ grasp.T_world_tcp_grasp[:3, 1]
        assert abs(closing_in_block[0]) > 0.9, (yaw_t, closing_in_block)
        assert grasp.width < 0.03
    scene = estimate_scene(request(Tt, Tb, Tb @ make_transform(t=[0, 0, 0.05]), target="tongue", base="slot_block"))
    assert not any(fits_across_tight_axis(scene, c) for c in candidates(scene, PinocchioConfig())[0])  # a stack


def test_a_thin_block_placed_flat_against_the_base_is_held_off_centre(planner: PinocchioGraspPlanner) -> None:
    """A tongue put against the broad face of another: pads across its 10 mm would sit between
    the two, and 27 mm pads across its 40 mm overhang its 10 mm thickness by 8.5 mm on both
    sides. Held flush with the face towards the base, the overhang goes the other way."""
    from cell.core.assembly.catalog import T_base_assembly

    Tt, Tb = on_table(0.5, -0.12, "tongue", 0.3), on_table(0.6, 0.1, "tongue", 0.0)
    Ta = Tb @ T_base_assembly("tongue", "tongue", "front", "+x")
    req = request(Tt, Tb, Ta, target="tongue", base="tongue", action="front")
    scene = estimate_scene(req)
    cands = candidates(scene, PinocchioConfig())[0]
    over = g.PAD_SIZE[0] / 2 - get_block("tongue").half_extents[0]
    assert sorted({round(c.shift, 4) for c in cands}) == [round(-over, 4), 0.0, round(over, 4)]
    grasp = planner.plan_grasp(req)
    T_a_tcp = invert(Ta) @ grasp.T_world_tcp_place
    assert abs(T_a_tcp[1, 1]) > 0.9  # closing across the 40 mm
    assert T_a_tcp[0, 3] == pytest.approx(over, abs=1e-6)  # away from the base, which is on the −x side


@pytest.mark.parametrize("action, face", [("front", "+x"), ("right", "-y")])
def test_a_peg_placed_beside_the_base_is_held_flush_and_released_without_standoff(planner, action, face) -> None:
    """27 mm pads on a ø20 peg overhang it by 3.5 mm along their width; centred, the overhang
    towards the base kept the peg 4 mm short of it (5.2 and 5.7 mm assembly errors measured).
    The line of contact may lie anywhere across a flat pad, so the peg is held flush with its
    side towards the base and goes all the way."""
    from cell.core.assembly.catalog import T_base_assembly
    from cell.plugins.motion.pinocchio.grasp import STANDOFFS, place_clearance
    from cell.plugins.motion.pinocchio.scene import estimate_scene as scene_of

    Tt, Tb = on_table(0.5, -0.12, "peg", 0.3), on_table(0.62, 0.08, "hole_block", 0.4)
    Ta = Tb @ T_base_assembly("hole_block", "peg", action, face)
    req = request(Tt, Tb, Ta, target="peg", base="block with the hole", action=action)
    scene = scene_of(req)
    over = g.PAD_SIZE[0] / 2 - get_block("peg").half_extents[0]
    assert round(over, 4) in {round(c.shift, 4) for c in candidates(scene, PinocchioConfig())[0]}
    grasp = planner.plan_grasp(req)
    chk = planner.planning.grasps.checker(scene)
    hit, standoff = place_clearance(chk, grasp.T_world_tcp_place, max(grasp.width - 0.016, 0.0), grasp.width, scene)
    assert hit is None and standoff < max(STANDOFFS)
    shift = grasp.T_target_tcp[:3, 3].copy()  # the TCP in the peg's frame
    shift[2] = 0.0
    assert np.linalg.norm(shift) == pytest.approx(over, abs=1e-4)
    away = Ta[:3, 3] - Tb[:3, 3]
    away[2] = 0.0
    assert (Ta[:3, :3] @ shift) @ away > 0.9 * over * np.linalg.norm(away)  # the overhang goes away from the base

"""The planner's collision checker on pinocchio + coal: the URDF's link meshes, the hand at the
commanded opening, exact block shapes, margins as distances, self-collision (real models)."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.geometry import make_transform
from cell.core.robot import gripper as g
from cell.plugins.motion.pinocchio.collision import CollisionChecker
from cell.plugins.motion.pinocchio.model import RobotModel, load_robot_model
from cell.plugins.motion.pinocchio.shapes import Box, Plane, signed_distance

DOWN = np.diag([1.0, -1.0, -1.0])   # TCP z (approach) pointing down
FLOOR = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))
FAR_FLOOR = Plane(np.array([0.0, 0.0, -5.0]), np.array([0.0, 0.0, 1.0]))


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return load_robot_model()


def cube(c: list[float], half: float = 0.02, name: str = "base[0]") -> Box:
    return Box(make_transform(t=c), np.full(3, half), name)


def test_the_link_meshes_are_checked(robot: RobotModel) -> None:
    q = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0])
    robot.fk_all(q)
    p4 = robot.placement("iiwa_link_4")[:3, 3]
    chk = CollisionChecker(robot, FAR_FLOOR, [cube(list(p4))])
    elbow = ("iiwa_link_3 vs base[0]", "iiwa_link_4 vs base[0]")   # the frame sits at the A4 joint
    assert chk.arm_collision(q) in elbow
    assert chk.config_collision(q, 0.08) in elbow
    # the same block half a metre away is clear
    assert CollisionChecker(robot, FAR_FLOOR, [cube(list(p4 + [0.0, 0.5, 0.0]))]).arm_collision(q) is None


def test_self_collision_is_found_and_the_zero_configuration_is_free(robot: RobotModel) -> None:
    chk = CollisionChecker(robot, FAR_FLOOR, [])
    assert chk.config_collision(np.zeros(7), g.STROKE) is None
    # the arm folded down onto its own base: the forearm, then the hand, meets link 0
    assert chk.config_collision(np.array([0.0, 2.0, 0.0, -2.0, 0.0, 0.0, 0.0]), g.STROKE) == "iiwa_link_0 vs iiwa_link_5"
    assert chk.config_collision(np.array([0.0, 1.5, 0.0, -2.0, 0.0, 1.5, 0.0]), g.STROKE) == "iiwa_link_0 vs gripper_body"
    assert chk.arm_collision(np.array([0.0, 1.5, 0.0, -2.0, 0.0, 1.5, 0.0])) == "iiwa_link_0 vs gripper_body"


def test_the_fingers_move_with_the_opening(robot: RobotModel) -> None:
    chk = CollisionChecker(robot, FAR_FLOOR, [cube([0.6, 0.0, 0.2], half=0.02)], block_margin=0.0)
    T = make_transform(DOWN, [0.6, 0.0, 0.2])
    assert chk.pose_collision(T, 0.06) is None                     # the cube fits between the pads
    assert chk.pose_collision(T, 0.035) in ("pad_left vs base[0]", "pad_right vs base[0]")
    q = np.array([0.0, 0.7, 0.0, -1.0, 0.0, 1.2, 0.0])
    robot.fk_all(q)
    T_tcp = robot.placement("tcp")
    chk_q = CollisionChecker(robot, FAR_FLOOR, [Box(T_tcp, np.full(3, 0.02), "base[0]")], block_margin=0.0)
    assert chk_q.config_collision(q, 0.06) is None
    assert chk_q.config_collision(q, 0.035) in ("pad_left vs base[0]", "pad_right vs base[0]")
    assert chk_q.config_collision(q, 0.06) is None                 # and back


def test_margins_are_distances(robot: RobotModel) -> None:
    h = 0.1
    T = make_transform(DOWN, [0.6, 0.0, h])
    gap = h - g.PAD_SIZE[2] / 2                                     # pad tips above the floor
    assert CollisionChecker(robot, FLOOR, [], plane_margin=gap - 0.001).pose_collision(T, 0.08) is None
    hit = CollisionChecker(robot, FLOOR, [], plane_margin=gap + 0.001).pose_collision(T, 0.08)
    assert hit in ("pad_left vs support plane", "pad_right vs support plane")
    side = cube([0.6, 0.04 + g.PAD_SIZE[1] + 0.02 + 0.005, h], name="base[0]")   # 5 mm beside the right pad (tool y is world −y)
    assert CollisionChecker(robot, FAR_FLOOR, [side], block_margin=0.004).pose_collision(T, 0.08) is None
    assert CollisionChecker(robot, FAR_FLOOR, [side], block_margin=0.006).pose_collision(T, 0.08) == "pad_right vs base[0]"


def test_clearance_is_the_distance_to_the_nearest_part(robot: RobotModel) -> None:
    q = np.array([0.0, 0.7, 0.0, -1.2, 0.0, 1.2, 0.0])
    robot.fk_all(q)
    z_tips = robot.placement("tcp")[2, 3] - g.PAD_SIZE[2] / 2
    z_low = z_tips - 0.03                                          # a floor 3 cm under the pad tips
    chk = CollisionChecker(robot, Plane(np.array([0.0, 0.0, z_low]), np.array([0.0, 0.0, 1.0])), [])
    d, pair = chk.clearance(q, 0.08)
    tcp_z = robot.placement("tcp")[:3, 2]
    assert abs(tcp_z[2] + 1.0) < 0.05                               # the tool points nearly down
    assert 0.0 < d <= 0.03 + 1e-6 and "support plane" in pair


def test_held_blocks_are_exact_cylinders_and_switch_with_the_grasp(robot: RobotModel) -> None:
    q = np.array([0.0, 0.7, 0.0, -1.2, 0.0, 1.2, 0.0])
    robot.fk_all(q)
    T_tcp = robot.placement("tcp")
    peg = Box(np.eye(4), np.array([0.015, 0.015, 0.03]), "target[0]", round=True)
    T_tcp_peg = make_transform(t=[0.0, 0.0, 0.03])                  # the peg sticks 3 cm out of the pads
    tip = T_tcp @ T_tcp_peg @ np.array([0.0, 0.0, 0.03, 1.0])
    # a cube whose corner region is inside the peg's bounding box but outside the cylinder
    corner = 0.015 * np.array([1.0, 1.0, 0.0]) * 0.95 + 0.004 * np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    obstacle_c = (T_tcp @ T_tcp_peg)[:3, :3] @ (corner + np.array([0.004, 0.004, 0.0])) + (T_tcp @ T_tcp_peg)[:3, 3]
    near = Box(make_transform((T_tcp @ T_tcp_peg)[:3, :3], obstacle_c), np.full(3, 0.004), "base[0]")
    assert signed_distance(Box(T_tcp @ T_tcp_peg, peg.half, "peg", True), near) > 0.0
    chk = CollisionChecker(robot, FAR_FLOOR, [near], block_margin=0.0)
    assert chk.config_collision(q, 0.03, [peg], [T_tcp_peg]) is None
    below = CollisionChecker(robot, Plane(tip[:3] + [0.0, 0.0, 0.002], np.array([0.0, 0.0, 1.0])), [], plane_margin=0.0)
    assert below.config_collision(q, 0.03, [peg], [T_tcp_peg]) == "held target[0] vs support plane"
    assert below.config_collision(q, 0.03) is None                 # nothing held: clear again
    assert below.config_collision(q, 0.03, [peg], [T_tcp_peg]) == "held target[0] vs support plane"


def test_answers_do_not_depend_on_the_query_order(robot: RobotModel) -> None:
    chk = CollisionChecker(robot, FLOOR, [cube([0.6, 0.0, 0.02])], plane_margin=0.003, block_margin=0.003)
    Q = np.random.default_rng(0).uniform(robot.limits.lower, robot.limits.upper, size=(150, 7))
    first = [chk.config_collision(q, 0.08) for q in Q]
    assert any(first) and not all(first)
    assert [chk.config_collision(q, 0.08) for q in Q[::-1]][::-1] == first

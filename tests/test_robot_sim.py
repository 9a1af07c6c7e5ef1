"""The PyBullet robot simulation: tracking, gripper, frames, collisions, camera projection."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest

from cell.core.data import CameraIntrinsics, JointTrajectory
from cell.core.geometry import make_transform, rot_x, rot_y, rot_z
from cell.core.robot import description as desc
from cell.core.robot.kinematics import frame_pose, load_pinocchio_model
from cell.core.robot.limits import JOINT_NAMES, iiwa14_limits
from cell.core.safety import SafetyGuard
from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480, render_rgbd
from cell.plugins.hardware.pybullet.robot_sim import RobotSim

DT = 0.005


@pytest.fixture
def sim() -> Iterator[RobotSim]:
    s = RobotSim()
    yield s
    s.close()


def box(client: int, half: list[float], pos: list[float], mass: float = 0.0, rgba: list[float] | None = None) -> int:
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba or [0.8, 0.2, 0.2, 1],
                              physicsClientId=client)
    return p.createMultiBody(mass, col, vis, basePosition=pos, physicsClientId=client)


def smooth_move(q0: np.ndarray, q1: np.ndarray, T: float) -> JointTrajectory:
    t = np.arange(0.0, T + 1e-12, DT)
    s = t / T
    d = (q1 - q0)[None, :]
    pos = (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]
    vel = ((30 * s**2 - 60 * s**3 + 30 * s**4) / T)[:, None]
    acc = ((60 * s - 180 * s**2 + 120 * s**3) / T**2)[:, None]
    return JointTrajectory(t=t, q=q0 + pos * d, qd=vel * d, qdd=acc * d, joint_names=JOINT_NAMES)


def test_tracks_a_guarded_smooth_move(sim: RobotSim) -> None:
    q0 = sim.joint_state().q.copy()
    q1 = q0 + np.array([0.6, -0.3, 0.5, 0.4, -0.6, 0.3, 1.0])
    stream = SafetyGuard(iiwa14_limits()).check_trajectory(smooth_move(q0, q1, 2.5), DT, q_start=q0)
    worst = 0.0
    for q_cmd in stream:
        sim.step_position_targets(q_cmd, n_substeps=5)
        worst = max(worst, float(np.abs(sim.joint_state().q - q_cmd).max()))
    end_error = float(np.abs(sim.joint_state().q - q1).max())
    assert worst < 1e-4, worst      # measured ≈ 3e-6 rad
    assert end_error < 1e-4, end_error
    assert sim.sim_time == pytest.approx(stream.shape[0] * DT)


def test_frames_match_pinocchio_at_a_base_offset() -> None:
    T_world_base = make_transform(rot_z(-0.4), [0.2, 0.1, 0.8])
    with RobotSim(T_world_base=T_world_base) as sim:
        model = load_pinocchio_model()
        data = model.createData()
        q = desc.HOME_Q + np.array([0.3, 0.2, -0.4, 0.3, 0.5, -0.2, 0.7])
        sim.reset_joints(q)
        for frame, T_sim in ((desc.TCP, sim.tcp_pose()), (desc.FLANGE, sim.flange_pose()),
                             (desc.CAMERA, sim.camera_pose())):
            np.testing.assert_allclose(T_sim, T_world_base @ frame_pose(model, data, q, frame), atol=1e-6)


def test_gripper_closes_on_a_40mm_box_and_detects_it(sim: RobotSim) -> None:
    x, y, z = sim.tcp_pose()[:3, 3]
    box(sim.client, [0.015, 0.015, 0.01], [x, y, z - 0.045])          # pedestal under the block
    block = box(sim.client, [0.02] * 3, [x, y + 0.008, z - 0.015], mass=0.05)
    p.changeDynamics(block, -1, lateralFriction=0.8, physicsClientId=sim.client)
    sim.step(50)
    result = sim.move_gripper(0.0, speed=0.1, force=20.0)
    assert result.object_detected and result.status == "contact_closing"
    assert result.width == pytest.approx(0.040, abs=2e-3)
    assert sim.contacts(block)
    # lift 0.1 m and the block comes along
    q0 = sim.joint_state().q.copy()
    q1 = q0 + np.array([0.0, -0.15, 0.0, 0.0, 0.0, 0.0, 0.0])
    z_before = p.getBasePositionAndOrientation(block, physicsClientId=sim.client)[0][2] - sim.tcp_pose()[2, 3]
    for q_cmd in smooth_move(q0, q1, 1.0).q:
        sim.step_position_targets(q_cmd)
    z_after = p.getBasePositionAndOrientation(block, physicsClientId=sim.client)[0][2] - sim.tcp_pose()[2, 3]
    assert abs(z_after - z_before) < 3e-3


def test_gripper_on_nothing_reports_no_object(sim: RobotSim) -> None:
    result = sim.move_gripper(0.0, speed=0.2, force=20.0)
    assert not result.object_detected and result.status == "at_target"
    assert result.width == pytest.approx(0.0, abs=1e-3)
    result = sim.move_gripper(0.14, speed=0.25, force=20.0)
    assert not result.object_detected and result.width == pytest.approx(0.14, abs=1e-3)
    assert result.duration == pytest.approx(0.14 / 0.25, abs=0.1)


def test_collision_queries(sim: RobotSim) -> None:
    assert not sim.self_collision()
    sim.reset_joints(np.zeros(7))
    assert not sim.self_collision()
    sim.reset_joints(desc.HOME_Q)
    x, y, z = sim.tcp_pose()[:3, 3]
    far = box(sim.client, [0.05] * 3, [x + 0.5, y, z])
    assert not sim.in_collision()
    assert sim.in_collision([far], margin=0.6)
    near = box(sim.client, [0.02] * 3, [x, y + 0.07, z - 0.04])   # overlaps a finger tip
    assert sim.in_collision([near])
    assert not sim.in_collision([near], ignore_links=desc.FINGER_LINKS)
    assert not sim.in_collision([far])


def test_attached_sim_leaves_the_client() -> None:
    c = p.connect(p.DIRECT)
    try:
        sim = RobotSim(client=c)
        assert sim.client == c and p.getNumBodies(physicsClientId=c) == 1
        sim.close()
        assert p.isConnected(c) and p.getNumBodies(physicsClientId=c) == 0
    finally:
        p.disconnect(c)


def test_camera_projection_and_depth() -> None:
    c = p.connect(p.DIRECT)
    try:
        half, pos = np.array([0.03, 0.05, 0.02]), np.array([0.5, 0.1, 0.02])
        body = box(c, half.tolist(), pos.tolist())
        intr = CameraIntrinsics(fx=610.0, fy=606.0, cx=305.5, cy=247.0, width=640, height=480)
        T_world_cam = make_transform(rot_x(np.pi) @ rot_y(0.25) @ rot_x(0.15) @ rot_z(0.4), [0.42, 0.05, 0.5])
        frame = render_rgbd(c, T_world_cam, intr)
        assert frame.rgb.dtype == np.uint8 and frame.rgb.shape == (480, 640, 3)
        assert frame.depth.dtype == np.float32 and frame.depth[0, 0] == 0.0    # background: no depth
        corners = pos + half * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        T_cam_world = np.linalg.inv(T_world_cam)
        uv = intr.project(corners @ T_cam_world[:3, :3].T + T_cam_world[:3, 3])
        vs, us = np.nonzero(frame.segmentation == body)
        # The silhouette of a box is the hull of its projected corners: compare extremes.
        assert abs(us.min() - uv[:, 0].min()) < 1.5 and abs(us.max() + 1 - uv[:, 0].max()) < 1.5
        assert abs(vs.min() - uv[:, 1].min()) < 1.5 and abs(vs.max() + 1 - uv[:, 1].max()) < 1.5
        # Back-projected depth lands on the box surface.
        z = frame.depth[vs, us].astype(np.float64)
        pts_cam = np.stack([(us + 0.5 - intr.cx) / intr.fx * z, (vs + 0.5 - intr.cy) / intr.fy * z, z], axis=1)
        pts = pts_cam @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
        off_surface = np.abs(np.max(np.abs(pts - pos) - half, axis=1))
        assert np.percentile(off_surface, 95) < 1.5e-3
        # Straight down onto the top face: depth is the height difference.
        T_down = make_transform(rot_x(np.pi), [pos[0], pos[1], 0.6])
        top = render_rgbd(c, T_down, intr)
        assert top.depth[int(intr.cy), int(intr.cx)] == pytest.approx(0.6 - 0.04, abs=1e-3)
    finally:
        p.disconnect(c)


def test_eye_in_hand_sees_a_block_below(sim: RobotSim) -> None:
    T_world_cam = sim.camera_pose()
    target = np.array([0.62, -0.05, 0.02])
    body = box(sim.client, [0.02] * 3, target.tolist())
    frame = render_rgbd(sim.client, T_world_cam)
    vs, us = np.nonzero(frame.segmentation == body)
    T_cam_world = np.linalg.inv(T_world_cam)
    corners = target + 0.02 * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    uv = D435I_COLOR_640x480.project(corners @ T_cam_world[:3, :3].T + T_cam_world[:3, 3])
    assert abs(us.min() - uv[:, 0].min()) < 1.5 and abs(us.max() + 1 - uv[:, 0].max()) < 1.5
    assert abs(vs.min() - uv[:, 1].min()) < 1.5 and abs(vs.max() + 1 - uv[:, 1].max()) < 1.5
    p_cam = T_cam_world @ np.r_[target + [0, 0, 0.02], 1.0]   # top face centre
    u, v = D435I_COLOR_640x480.project(p_cam[None, :3])[0]
    assert frame.depth[int(v), int(u)] == pytest.approx(p_cam[2], abs=2e-3)

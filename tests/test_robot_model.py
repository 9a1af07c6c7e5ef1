"""The robot description: limit table, generated URDF, Pinocchio ↔ PyBullet FK agreement."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from cell.core.geometry import make_transform, rot_x, rot_z
from cell.core.robot import description as desc
from cell.core.robot import gripper
from cell.core.robot.kinematics import frame_pose, load_pinocchio_model
from cell.core.robot.limits import JOINT_NAMES, TORQUE, iiwa14_limits, iiwa14_torque_limits


def test_limit_table_values() -> None:
    lim = iiwa14_limits()
    assert lim.names == tuple(f"iiwa_joint_{i}" for i in range(1, 8))
    np.testing.assert_allclose(lim.upper, [2.9671, 2.0944, 2.9671, 2.0944, 2.9671, 2.0944, 3.0543], atol=1e-4)
    np.testing.assert_allclose(lim.lower, -lim.upper)
    np.testing.assert_allclose(lim.velocity, [1.4835, 1.4835, 1.7453, 1.3090, 2.2689, 2.3562, 2.3562], atol=1e-4)
    np.testing.assert_allclose(lim.acceleration, [8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72])
    np.testing.assert_allclose(iiwa14_torque_limits(), [320, 320, 176, 176, 110, 40, 40])


def test_urdf_carries_project_limits_and_absolute_meshes() -> None:
    path = desc.robot_urdf_path()
    root = ET.parse(path).getroot()
    lim = iiwa14_limits()
    joints = {j.get("name"): j for j in root.iter("joint")}
    for i, name in enumerate(JOINT_NAMES):
        el = joints[name].find("limit")
        assert el is not None
        assert float(el.get("lower")) == pytest.approx(lim.lower[i])
        assert float(el.get("upper")) == pytest.approx(lim.upper[i])
        assert float(el.get("velocity")) == pytest.approx(lim.velocity[i])
        assert float(el.get("effort")) == pytest.approx(TORQUE[i])
    meshes = [m.get("filename") for m in root.iter("mesh")]
    assert meshes and all(Path(m).is_absolute() and Path(m).exists() for m in meshes)
    assert {l.get("name") for l in root.iter("link")} >= {desc.FLANGE, desc.TCP, desc.CAMERA, *desc.FINGER_LINKS}


def test_urdf_path_is_deterministic_and_keyed_by_hand_eye() -> None:
    a, b = desc.robot_urdf_path(), desc.robot_urdf_path()
    assert a == b and a.read_text() == desc.robot_urdf_string()
    other = desc.robot_urdf_path(make_transform(rot_z(0.1), [0.05, 0.0, 0.1]))
    assert other != a


def test_pinocchio_loads_with_table_limits_and_flange_height() -> None:
    full = load_pinocchio_model(lock_fingers=False)
    assert full.nq == 9
    arm = load_pinocchio_model()
    assert arm.nq == 7 and tuple(arm.names[1:]) == JOINT_NAMES
    lim = iiwa14_limits()
    np.testing.assert_allclose(arm.velocityLimit, lim.velocity)
    np.testing.assert_allclose(arm.effortLimit, TORQUE)
    np.testing.assert_allclose(arm.upperPositionLimit, lim.upper)
    data = arm.createData()
    T_flange = frame_pose(arm, data, np.zeros(7), desc.FLANGE)
    np.testing.assert_allclose(T_flange[:3, 3], [0, 0, 1.306], atol=1e-9)
    T_tcp = frame_pose(arm, data, np.zeros(7), desc.TCP)
    np.testing.assert_allclose(T_tcp[:3, 3], [0, 0, 1.306 + gripper.TCP_OFFSET], atol=1e-9)
    np.testing.assert_allclose(T_tcp[:3, :3], T_flange[:3, :3], atol=1e-12)
    T_cam = frame_pose(arm, data, np.zeros(7), desc.CAMERA)
    np.testing.assert_allclose(np.linalg.inv(T_flange) @ T_cam, desc.default_T_flange_cam(), atol=1e-9)


def test_pinocchio_and_pybullet_fk_agree() -> None:
    T_flange_cam = make_transform(rot_x(0.2) @ rot_z(np.pi / 2), [0.06, 0.01, 0.09])
    model = load_pinocchio_model(T_flange_cam, lock_fingers=False)
    data = model.createData()
    T_world_base = make_transform(rot_z(0.7), [0.3, -0.2, 0.75])
    c = p.connect(p.DIRECT)
    try:
        pos = T_world_base[:3, 3].tolist()
        quat = p.getQuaternionFromEuler([0, 0, 0.7])
        body = p.loadURDF(str(desc.robot_urdf_path(T_flange_cam)), pos, quat, useFixedBase=True, physicsClientId=c)
        index = {p.getJointInfo(body, i, physicsClientId=c)[12].decode(): i
                 for i in range(p.getNumJoints(body, physicsClientId=c))}
        joint = {p.getJointInfo(body, i, physicsClientId=c)[1].decode(): i
                 for i in range(p.getNumJoints(body, physicsClientId=c))}
        rng = np.random.default_rng(0)
        lim = iiwa14_limits()
        for _ in range(20):
            q = np.r_[rng.uniform(lim.lower, lim.upper), rng.uniform(0, 0.07, 2)]
            for name, v in zip((*JOINT_NAMES, *desc.FINGER_JOINT_NAMES), q):
                p.resetJointState(body, joint[name], float(v), physicsClientId=c)
            for frame in (desc.FLANGE, desc.TCP, desc.CAMERA, *desc.FINGER_LINKS):
                T_pin = T_world_base @ frame_pose(model, data, q, frame)
                s = p.getLinkState(body, index[frame], computeForwardKinematics=True, physicsClientId=c)
                R_pb = np.array(p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
                np.testing.assert_allclose(s[4], T_pin[:3, 3], atol=1e-6, err_msg=frame)
                np.testing.assert_allclose(R_pb, T_pin[:3, :3], atol=1e-6, err_msg=frame)
    finally:
        p.disconnect(c)


def test_home_pose_looks_down_within_limits() -> None:
    lim = iiwa14_limits()
    assert np.all(desc.HOME_Q > lim.lower + 0.1) and np.all(desc.HOME_Q < lim.upper - 0.1)
    arm = load_pinocchio_model()
    data = arm.createData()
    T_tcp = frame_pose(arm, data, desc.HOME_Q, desc.TCP)
    T_cam = frame_pose(arm, data, desc.HOME_Q, desc.CAMERA)
    np.testing.assert_allclose(T_tcp[:3, 2], [0, 0, -1], atol=1e-3)   # approach axis down
    np.testing.assert_allclose(T_cam[:3, 2], [0, 0, -1], atol=1e-3)   # camera looks down
    np.testing.assert_allclose(T_tcp[:3, 3], [0.60, 0.0, 0.45], atol=2e-3)
    elbow = frame_pose(arm, data, desc.HOME_Q, "iiwa_link_4")
    assert elbow[2, 3] > 0.6  # elbow up


def test_default_hand_eye_looks_along_tool_z() -> None:
    T = desc.default_T_flange_cam()
    np.testing.assert_allclose(T[:3, 2], [0, 0, 1])
    assert T[2, 3] < gripper.TCP_OFFSET

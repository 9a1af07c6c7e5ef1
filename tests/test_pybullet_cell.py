"""The simulated cell: seeded scenes, the `pybullet` driver contract, its safety refusals,
and the simulator oracle (ground truth and the success check)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from cell.core.blocks.vocabulary import UnknownBlockError
from cell.core.data import GripperCommand, JointTrajectory
from cell.core.errors import PluginError, SafetyViolation
from cell.core.geometry import invert, make_transform, rot_z
from cell.core.stages import StageContext
from cell.plugins.hardware.pybullet.bodies import set_block_pose
from cell.plugins.hardware.pybullet.driver import PyBulletConfig, PyBulletDriver
from cell.plugins.hardware.pybullet.oracle import PyBulletOracle
from cell.plugins.hardware.pybullet.scene import SceneConfig, sample_scene


@pytest.fixture(scope="module")
def cell():
    drv = PyBulletDriver(PyBulletConfig())
    drv.setup(StageContext(plugin="pybullet"))
    oracle = PyBulletOracle(drv)
    yield drv, oracle
    drv.close()


def _poses(drv):
    w = drv.world
    return {b: np.round(w.scene.T_world_block(w.client, b), 9) for b in w.scene.bodies}


def test_same_seed_same_scene(cell):
    drv, oracle = cell
    t1 = oracle.reset(11)
    p1 = _poses(drv)
    oracle.reset(12)
    t2 = oracle.reset(11)
    p2 = _poses(drv)
    assert t1 == t2
    assert p1.keys() == p2.keys() and all(np.allclose(p1[k], p2[k], atol=1e-6) for k in p1)


def test_scene_ranges():
    cfg = SceneConfig()
    for seed in range(30):
        s = sample_scene(seed, cfg)
        assert 2 <= len(s.blocks) <= 8
        tilt = np.degrees(np.arccos(s.T_world_plane[2, 2]))
        assert tilt <= 15.0 + 1e-9
        assert s.block(s.target_id).type != "" and s.target_id != s.base_id
    with pytest.raises(UnknownBlockError):
        sample_scene(0, cfg, target_type="dodecahedron")


def test_capture_contract_and_ground_truth(cell):
    drv, oracle = cell
    task = oracle.reset(5)
    obs = drv.capture()
    assert obs.rgb.shape == (480, 640, 3) and obs.rgb.dtype == np.uint8
    K = obs.camera.intrinsics
    assert (K.fx, K.fy, K.cx, K.cy) == (610.0, 610.0, 320.0, 240.0)
    assert obs.depth.shape == (480, 640) and obs.depth.dtype == np.float32
    # camera pose = FK flange pose · hand-eye
    w = drv.world
    assert np.allclose(obs.camera.T_world_cam, w.robot.flange_pose() @ w.robot.T_flange_cam, atol=1e-6)
    g = oracle.true_grounding((obs.width, obs.height))
    poses = oracle.true_poses()
    for role, T in (("target", poses.T_cam_target), ("base", poses.T_cam_base)):
        u, v = K.project(T[None, :3, 3])[0]
        x1, y1, x2, y2 = getattr(g, role).box_xyxy
        assert x1 - 2 <= u <= x2 + 2 and y1 - 2 <= v <= y2 + 2, role
        d = obs.depth[int(np.clip(v, 0, 479)), int(np.clip(u, 0, 639))]
        assert abs(d - T[2, 3]) < 0.05  # the surface seen at the centre is within a block size
    assert g.target.phrase == task.instruction[task.target_span[0]:task.target_span[1]]
    assert g.action == task.action
    assert oracle.identify(g) == {"target_id": task.target_id, "base_id": task.base_id}


def test_hand_eye_config_moves_the_camera():
    T = make_transform(rot_z(np.pi / 2), [0.05, 0.0, 0.11])
    drv = PyBulletDriver(PyBulletConfig(hand_eye=tuple(T.reshape(-1))))
    drv.setup()
    try:
        obs = drv.capture()
        assert np.allclose(invert(drv.world.robot.flange_pose()) @ obs.camera.T_world_cam, T, atol=1e-6)
    finally:
        drv.close()


def _move(q0, q1, T=2.0, n=401):
    t = np.linspace(0, T, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / T)
    sd = 0.5 * np.pi / T * np.sin(np.pi * t / T)
    sdd = 0.5 * (np.pi / T) ** 2 * np.cos(np.pi * t / T)
    dq = q1 - q0
    return JointTrajectory(t, q0 + np.outer(s, dq), np.outer(sd, dq), np.outer(sdd, dq),
                           tuple(f"iiwa_joint_{i}" for i in range(1, 8)))


def test_execute_tracks_a_valid_trajectory(cell):
    drv, _ = cell
    q0 = drv.joint_state().q
    q1 = q0 + np.array([0.2, -0.1, 0.1, 0.15, -0.1, 0.1, 0.3])
    drv.execute(_move(q0, q1))
    assert np.abs(drv.joint_state().q - q1).max() < 1e-3
    drv.execute(_move(q1, q0))


@pytest.mark.parametrize("kind, joint, quantity", [
    ("position", "iiwa_joint_2", "position"),
    ("velocity", "iiwa_joint_4", "velocity"),
])
def test_trajectories_beyond_limits_are_refused_without_moving(cell, kind, joint, quantity):
    drv, _ = cell
    q0 = drv.joint_state().q.copy()
    j = int(joint[-1]) - 1
    q1 = q0.copy()
    if kind == "position":
        q1[j] = 2.2  # beyond ±2.0944 rad
        traj = _move(q0, q1, T=6.0)
    else:
        q1[j] += 1.0
        traj = _move(q0, q1, T=0.5)  # peak π/2·1.0/0.5 ≈ 3.1 rad/s > 1.309
    with pytest.raises(SafetyViolation) as ei:
        drv.execute(traj)
    assert ei.value.joint == joint and ei.value.quantity == quantity
    assert joint in str(ei.value)
    assert np.abs(drv.joint_state().q - q0).max() < 1e-6  # the arm did not move


def test_nan_commands_are_refused(cell):
    drv, _ = cell
    q0 = drv.joint_state().q.copy()
    traj = _move(q0, q0 + 0.1)
    q = np.array(traj.q)
    q[200, 5] = np.nan
    with pytest.raises(ValueError, match="NaN"):  # the data type already refuses it
        JointTrajectory(traj.t, q, traj.qd, traj.qdd, traj.joint_names)
    with pytest.raises(SafetyViolation) as si:  # and the per-cycle guard too
        drv.guard.check_command(q[200], q[199], 0.005)
    assert si.value.joint == "iiwa_joint_6" and si.value.quantity == "nan"


def test_gripper_reports_no_object_when_empty(cell):
    drv, oracle = cell
    oracle.reset(3)
    assert drv.gripper(GripperCommand(0.0, 0.1, 20.0)) is False
    assert drv.gripper(GripperCommand(0.14, 0.2, 20.0)) is False


def test_success_check_on_assembled_and_misplaced_target(cell):
    drv, oracle = cell
    task = oracle.reset(8)
    w = drv.world
    tid = task.target_id
    T_goal = w.T_world_assembly_now()
    set_block_pose(w.client, w.scene.bodies[tid], w.scene.block_specs[tid], T_goal)
    v = oracle.verify()
    assert v.success and v.assembly_error_mm < 1.5 and v.rotation_error_deg < 1.0
    set_block_pose(w.client, w.scene.bodies[tid], w.scene.block_specs[tid],
                   make_transform(None, [0.02, 0.0, 0.0]) @ w.T_world_assembly_now())
    v = oracle.verify()
    assert not v.success and v.assembly_error_mm > 5 and "assembly error" in v.details["reason"]


@pytest.mark.parametrize("module, cls", [("cell.plugins.grounding.oracle", "OracleGrounder"),
                                         ("cell.plugins.pose.oracle", "OraclePose")])
def test_oracle_plugins_refuse_without_a_simulator(module, cls):
    import importlib
    stage = getattr(importlib.import_module(module), cls)()
    with pytest.raises(PluginError, match="privileged"):
        stage.setup(StageContext(plugin="x", oracle=None))


def test_cell_scene_writes_rgb_overlay_and_json(tmp_path):
    r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "scene", "--seed", "2", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rec = json.loads((tmp_path / "scene.json").read_text())
    for k in ("instruction", "target_span", "base_span", "action", "target_id", "base_id", "blocks", "T_world_cam",
              "K", "T_cam_assembly"):
        assert k in rec
    s, e = rec["target_span"]
    assert rec["instruction"][s:e].lower().startswith("the")
    assert np.asarray(rec["T_cam_assembly"]).shape == (4, 4) and np.asarray(rec["K"]).shape == (3, 3)
    assert {b["id"] for b in rec["blocks"]} >= {rec["target_id"], rec["base_id"]}
    assert (tmp_path / "rgb.png").stat().st_size > 10000 and (tmp_path / "overlay.png").exists()


def test_rendering_follows_opencv_pixel_convention():
    """A point that K projects to (u, v) is drawn in pixel (round(u), round(v)): the mean
    offset of many small squares' pixel centroids from their projections is ~0."""
    import pybullet as p

    from cell.core.geometry import rot_x
    from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480 as K
    from cell.plugins.hardware.pybullet.camera import render_rgbd
    c = p.connect(p.DIRECT)
    try:
        marks = []
        for x in np.linspace(-0.18, 0.18, 7):
            for y in np.linspace(-0.12, 0.12, 5):
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.008, 0.008, 0.001], physicsClientId=c)
                marks.append((p.createMultiBody(0, -1, vis, [x, y, 0.0], physicsClientId=c), x, y))
        T = make_transform(rot_x(np.pi), [0.0, 0.0, 0.5])
        r = render_rgbd(c, T)
        off = []
        for body, x, y in marks:
            ys, xs = np.nonzero(r.segmentation == body)
            uv = K.project((invert(T) @ np.array([x, y, 0.001, 1.0]))[None, :3])[0]
            off.append([xs.mean() - uv[0], ys.mean() - uv[1]])
        assert np.abs(np.mean(off, axis=0)).max() < 0.1
    finally:
        p.disconnect(c)

"""Construction of the stage data types validates and raises typed errors."""

import json

import numpy as np
import pytest

from cell.core.data import (
    Camera, CameraIntrinsics, EpisodeResult, Grasp, GroundedPhrase, GroundingResult, JointLimits, JointState,
    JointTrajectory, MotionPlan, Observation, PlanStep, PoseResult, GripperCommand,
)
from cell.core.errors import CellError, ValidationError
from cell.core.geometry import check_transform, invert, make_transform, rot_z, rotation_distance, orthonormalize

INTR = CameraIntrinsics(610.0, 610.0, 320.0, 240.0, 640, 480)


def cam():
    return Camera(INTR, np.eye(4))


def test_errors_share_one_base():
    assert issubclass(ValidationError, CellError)


@pytest.mark.parametrize("T, msg", [
    (np.eye(3), "shape"),
    (np.full((4, 4), np.nan), "NaN"),
    (np.diag([1.0, 1.0, -1.0, 1.0]), "det"),
    (np.diag([1.2, 1.0, 1.0, 1.0]), "orthonormal"),
    (np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1.0]]), "last row"),
])
def test_transform_validation(T, msg):
    with pytest.raises(ValidationError, match=msg):
        check_transform(T)


def test_transform_helpers():
    T = make_transform(rot_z(0.3), [0.1, 0.2, 0.3])
    assert np.allclose(invert(T) @ T, np.eye(4))
    assert rotation_distance(T[:3, :3], np.eye(3)) == pytest.approx(0.3)
    R = orthonormalize(rot_z(0.2) + 0.01)
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) > 0


def test_intrinsics_and_projection():
    assert INTR.K[0, 2] == 320
    uv = INTR.project(np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0]]))
    assert np.allclose(uv, [[320, 240], [381, 240]])
    with pytest.raises(ValidationError):
        CameraIntrinsics(-1.0, 610.0, 320.0, 240.0, 640, 480)
    with pytest.raises(ValidationError):
        CameraIntrinsics(610.0, 610.0, 320.0, 240.0, 0, 480)


def test_observation_checks():
    rgb = np.zeros((480, 640, 3), np.uint8)
    obs = Observation(rgb, cam(), 1.5, np.ones((480, 640), np.float32))
    assert obs.width == 640 and not obs.rgb.flags.writeable
    rgb[0, 0] = 255  # the observation owns a copy
    assert obs.rgb[0, 0, 0] == 0
    with pytest.raises(ValidationError, match="uint8"):
        Observation(np.zeros((480, 640, 3), np.float32), cam())
    with pytest.raises(ValidationError, match="H×W×3"):
        Observation(np.zeros((480, 640), np.uint8), cam())
    with pytest.raises(ValidationError, match="intrinsics"):
        Observation(np.zeros((240, 320, 3), np.uint8), cam())
    with pytest.raises(ValidationError, match="depth"):
        Observation(rgb, cam(), depth=np.zeros((10, 10), np.float32))
    with pytest.raises(ValidationError, match="≥ 0"):
        Observation(rgb, cam(), depth=-np.ones((480, 640), np.float32))


def test_grounding_checks():
    g = GroundedPhrase([10, 10, 50, 60], 0.9, "the red cube", (4, 16))
    res = GroundingResult(g, g, (640, 480), "put the red cube on the blue cube", "stack")
    assert res.target.span == (4, 16)
    with pytest.raises(ValidationError, match="x1 < x2"):
        GroundedPhrase([50, 10, 10, 60], 0.9)
    with pytest.raises(ValidationError, match="score"):
        GroundedPhrase([10, 10, 50, 60], 1.5)
    with pytest.raises(ValidationError, match="outside"):
        GroundingResult(GroundedPhrase([10, 10, 700, 60], 0.9), g, (640, 480), "x" * 40)
    with pytest.raises(ValidationError, match="action"):
        GroundingResult(g, g, (640, 480), "x" * 40, "juggle")
    with pytest.raises(ValidationError, match="span"):
        GroundingResult(GroundedPhrase([1, 1, 5, 5], 0.5, "a", (0, 99)), g, (640, 480), "short")
    assert GroundedPhrase([10, 10, 50, 60], 0.9, "the orange box", block_type="hole_block").block_type == "hole_block"
    with pytest.raises(ValidationError, match="block type"):
        GroundedPhrase([10, 10, 50, 60], 0.9, "the orange box", block_type="box")


def test_a_grounding_crosses_the_sunrise_service_with_its_block_types():
    from cell.plugins.hardware.iiwa.simservice import grounding_from_json, grounding_to_json

    g = GroundingResult(GroundedPhrase([10, 10, 50, 60], 0.9, "the white pin", block_type="peg"),
                        GroundedPhrase([60, 10, 90, 60], 0.8, "the orange box", block_type="hole_block"),
                        (640, 480), "insert the white pin into the hole of the orange box", "insert")
    back = grounding_from_json(json.loads(json.dumps(grounding_to_json(g))))
    assert (back.target.block_type, back.base.block_type, back.action) == ("peg", "hole_block", "insert")
    bad = grounding_to_json(g)
    bad["base"]["block_type"] = "socket"
    with pytest.raises(ValidationError, match="block type"):
        grounding_from_json(bad)


def test_pose_grasp_checks():
    T = make_transform(rot_z(0.1), [0, 0, 0.5])
    p = PoseResult(T, T, T)
    w = p.in_world(make_transform(None, [1, 0, 0]))
    assert np.allclose(w["T_world_target"][:3, 3], [1, 0, 0.5])
    bad = T.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValidationError, match="T_cam_base"):
        PoseResult(T, bad, T)
    with pytest.raises(ValidationError, match="width"):
        Grasp(T, np.eye(4), T, -0.01)


def test_trajectory_checks():
    t = np.linspace(0, 1, 5)
    q = np.zeros((5, 2))
    tr = JointTrajectory(t, q, q, q, ("a", "b"))
    assert tr.duration == 1.0 and np.allclose(tr.sample(0.5), 0)
    with pytest.raises(ValidationError, match="increasing"):
        JointTrajectory([0, 0.5, 0.5, 0.7, 1.0], q, q, q, ("a", "b"))
    with pytest.raises(ValidationError, match="start at 0"):
        JointTrajectory(t + 1, q, q, q, ("a", "b"))
    with pytest.raises(ValidationError, match="shape"):
        JointTrajectory(t, np.zeros((4, 2)), q, q, ("a", "b"))
    with pytest.raises(ValidationError, match="names"):
        JointTrajectory(t, q, q, q, ("a",))
    with pytest.raises(ValidationError):
        PlanStep("x")
    plan = MotionPlan((PlanStep("m", trajectory=tr), PlanStep("g", gripper=GripperCommand(0.02))))
    assert plan.duration == 1.0 and len(plan.trajectories) == 1


def test_joint_types():
    JointState(("a", "b"), [0, 1])
    with pytest.raises(ValidationError, match="unique"):
        JointState(("a", "a"), [0, 1])
    with pytest.raises(ValidationError, match="upper"):
        JointLimits(("a",), [1.0], [0.0], [1.0], [1.0])


def test_episode_result_json():
    r = EpisodeResult(False, "x", {"pose": "p"}, (), failure_stage="pose", error="boom")
    j = r.to_json()
    assert j["failure_stage"] == "pose" and j["success"] is False and j["assembly_error_mm"] is None
    with pytest.raises(ValidationError):
        EpisodeResult(True, "x", {}, (), failure_stage="pose")
    with pytest.raises(ValidationError):
        EpisodeResult(False, "x", {}, (), failure_stage="dance")

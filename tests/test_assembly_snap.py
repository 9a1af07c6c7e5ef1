"""Snapping a regressed assembly pose onto the catalogue (cell.core.assembly.snap): the nearest
valid assembly of the two types, composed with the base pose as the ground truth is, within a
gate; the parsed action narrows the candidates; bad input is a typed error."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.assembly.catalog import valid_actions
from cell.core.assembly.snap import assembly_candidates, snap_assembly
from cell.core.assembly.transforms import plan_assembly
from cell.core.errors import ValidationError
from cell.core.geometry import make_transform, rot_x, rot_z

UP_CAM = np.array([0.0, -0.8, -0.6])  # a camera looking down at the table, tilted
R_CAM_BASE = np.column_stack([np.array([1.0, 0, 0]), np.cross(UP_CAM, [1.0, 0, 0]), UP_CAM])


def _base_pose(yaw: float = 0.3) -> np.ndarray:
    return make_transform(R_CAM_BASE @ rot_z(yaw), np.array([0.02, -0.01, 0.40]))


def _truth(base: str, target: str, action: str, T_cam_base: np.ndarray) -> np.ndarray:
    return plan_assembly(base, target, action, T_cam_base, np.array([0.0, 0, 1]), cam_right_ref=np.array([1.0, 0, 0]),
                         up_ref=UP_CAM).T_ref_assembly


@pytest.mark.parametrize("base,target", [("hole_block", "peg"), ("slot_block", "tongue"), ("cube", "bar"),
                                         ("cylinder", "cube"), ("bar", "tongue")])
def test_a_nearby_regression_snaps_to_its_assembly_exactly(base: str, target: str) -> None:
    Tb = _base_pose()
    for action in valid_actions(base, target):
        truth = _truth(base, target, action, Tb)
        noisy = truth.copy()
        noisy[:3, 3] += np.array([0.004, -0.003, 0.005])  # 7 mm off, rotation off too
        noisy[:3, :3] = noisy[:3, :3] @ rot_x(0.2)
        s = snap_assembly(noisy, Tb, base, target, UP_CAM)
        assert s.snapped and s.candidates == len(valid_actions(base, target))
        np.testing.assert_allclose(s.T_cam_assembly, truth, atol=1e-12)
        assert s.distance == pytest.approx(np.linalg.norm([0.004, -0.003, 0.005]))
        assert s.action is not None and _truth(base, target, s.action, Tb)[:3, 3] == pytest.approx(truth[:3, 3])


def test_symmetric_base_representative_does_not_matter() -> None:
    """A cube's pose estimate is any of its 24 symmetric equivalents; the snapped pose is the same."""
    from cell.core.blocks.catalog import get_block
    Tb = _base_pose(0.7)
    truth = _truth("cube", "peg", "left", Tb)
    for S in get_block("cube").symmetries.discrete:
        s = snap_assembly(truth, Tb @ np.asarray(S), "cube", "peg", UP_CAM)
        np.testing.assert_allclose(s.T_cam_assembly, truth, atol=1e-9)


def test_gate_keeps_a_far_regression_as_it_is() -> None:
    Tb = _base_pose()
    far = Tb.copy()
    far[:3, 3] += np.array([0.0, 0.0, -0.20])  # 20 cm toward the camera: no assembly is there
    s = snap_assembly(far, Tb, "cube", "cube", UP_CAM, gate=0.04)
    assert not s.snapped and s.action is None and s.distance > 0.1
    np.testing.assert_array_equal(s.T_cam_assembly, far)
    assert snap_assembly(far, Tb, "cube", "cube", UP_CAM, gate=1.0).snapped


def test_the_parsed_action_narrows_the_candidates() -> None:
    Tb = _base_pose()
    stack = _truth("cube", "cube", "stack", Tb)
    s = snap_assembly(stack, Tb, "cube", "cube", UP_CAM, gate=1.0, action="front")
    assert s.action == "front" and s.candidates == 1
    np.testing.assert_allclose(s.T_cam_assembly, _truth("cube", "cube", "front", Tb))
    far = Tb.copy()
    far[:3, 3] += np.array([0.0, 0.0, -0.20])
    s = snap_assembly(far, Tb, "cube", "cube", UP_CAM, gate=0.04, action="front")  # the action is known: no gate
    assert s.snapped and s.action == "front"
    # an action that is not valid for the pair is ignored (insert needs a hole and a peg)
    s = snap_assembly(stack, Tb, "cube", "cube", UP_CAM, action="insert")
    assert s.action == "stack" and s.candidates == len(valid_actions("cube", "cube"))


def test_candidates_follow_the_catalogue_order() -> None:
    Tb = _base_pose()
    c = assembly_candidates("hole_block", "peg", Tb, UP_CAM)
    assert [a for a, _, _ in c] == list(valid_actions("hole_block", "peg"))
    assert all(f is None for a, f, _ in c if a in ("insert", "stack"))
    assert all(f in ("+x", "-x", "+y", "-y") for a, f, _ in c if a in ("front", "back", "left", "right"))


def test_bad_input_is_a_typed_error() -> None:
    Tb = _base_pose()
    with pytest.raises(ValidationError):
        snap_assembly(np.eye(3), Tb, "cube", "cube", UP_CAM)
    bad = Tb.copy()
    bad[0, 3] = np.nan
    with pytest.raises(ValidationError):
        snap_assembly(Tb, bad, "cube", "cube", UP_CAM)
    with pytest.raises(ValidationError, match="gate"):
        snap_assembly(Tb, Tb, "cube", "cube", UP_CAM, gate=-1.0)
    with pytest.raises(ValidationError):
        snap_assembly(Tb, Tb, "cube", "no_such_block", UP_CAM)

"""Assembly catalogue: valid triples, relative transforms, view-dependent poses, and PyBullet
checks that every valid assembly is in contact, not interpenetrating and at rest."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from cell.core.assembly.catalog import (FACE_NORMALS, FACES, SIDE_ACTIONS, SIDE_GAP, InvalidAssemblyError,
                                        T_base_assembly, approach_direction, valid_actions,
                                        valid_combinations, why_invalid)
from cell.core.assembly.transforms import (assembly_pose, canonical_base_pose, plan_assembly,
                                           side_face, view_frame)
from cell.core.blocks.catalog import get_block
from cell.core.blocks.vocabulary import BLOCK_TYPES, UnknownBlockError
from cell.core.data.actions import ACTIONS
from cell.core.errors import ValidationError
from cell.core.geometry import invert, make_transform, rot_x, rot_y, rot_z, rotation_distance
from cell.plugins.hardware.pybullet.bodies import (create_block_body, get_block_pose, set_block_pose)

MM = 1e-3
COMBOS = valid_combinations()
STACK_BASES = {"cube", "bar", "cylinder", "hole_block", "slot_block"}


# --- catalogue ------------------------------------------------------------------------------


def test_valid_combinations_summary() -> None:
    by_action = {a: [(b, t) for b, t, x in COMBOS if x == a] for a in ACTIONS}
    assert by_action["insert"] == [("hole_block", "peg")]
    assert by_action["combine"] == [("slot_block", "tongue")]
    for a in SIDE_ACTIONS:
        assert len(by_action[a]) == len(BLOCK_TYPES) ** 2
    stack = set(by_action["stack"])
    assert {b for b, _ in stack} == STACK_BASES
    assert ("hole_block", "peg") not in stack and ("hole_block", "tongue") not in stack
    assert ("slot_block", "tongue") not in stack and ("slot_block", "peg") in stack
    assert ("cube", "tongue") in stack and ("cylinder", "hole_block") in stack
    assert len(stack) == 32
    assert len(COMBOS) == len(set(COMBOS)) == 4 * 49 + 32 + 2
    assert valid_actions("hole_block", "peg") == ("insert", "front", "right", "left", "back")
    assert valid_actions("peg", "cube") == ("front", "right", "left", "back")


@pytest.mark.parametrize("base,target,action,pattern", [
    ("cube", "peg", "insert", "no hole"),
    ("hole_block", "cylinder", "insert", "only a peg"),
    ("hole_block", "cube", "insert", "only a peg"),
    ("cube", "tongue", "combine", "no slot"),
    ("slot_block", "bar", "combine", "only a tongue"),
    ("peg", "cube", "stack", "top is 20 mm"),
    ("tongue", "cube", "stack", "top is 10 mm"),
    ("hole_block", "peg", "stack", "drop into the hole"),
    ("slot_block", "tongue", "stack", "drop into the slot"),
])
def test_invalid_combinations_raise_with_reason(base: str, target: str, action: str, pattern: str) -> None:
    assert why_invalid(base, target, action) is not None
    with pytest.raises(InvalidAssemblyError, match=pattern) as exc:
        T_base_assembly(base, target, action)
    assert isinstance(exc.value, ValidationError)
    with pytest.raises(InvalidAssemblyError, match=pattern):
        approach_direction(base, target, action)
    with pytest.raises(InvalidAssemblyError, match=pattern):
        assembly_pose(base, target, action, np.eye(4), np.array([0, 1.0, 0]))


def test_unknown_names_raise() -> None:
    with pytest.raises(UnknownBlockError):
        valid_actions("sphere", "cube")
    with pytest.raises(UnknownBlockError):
        T_base_assembly("cube", "pyramid", "stack")
    with pytest.raises(InvalidAssemblyError, match="unknown action"):
        T_base_assembly("cube", "cube", "glue")
    with pytest.raises(InvalidAssemblyError, match="face"):
        T_base_assembly("cube", "cube", "front")


def _aabb(spec_type: str, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    V = get_block(spec_type).mesh.vertices @ T[:3, :3].T + T[:3, 3]
    return V.min(0), V.max(0)


@pytest.mark.parametrize("combo", COMBOS, ids=["-".join(c) for c in COMBOS])
def test_relative_transform_geometry(combo: tuple[str, str, str]) -> None:
    base, target, action = combo
    hb = get_block(base).half_extents
    faces = FACES if action in SIDE_ACTIONS else (None,)
    for face in faces:
        T = T_base_assembly(base, target, action, face)
        assert T.shape == (4, 4) and T.dtype == np.float64
        assert np.allclose(T[:3, :3], np.eye(3))
        lo, hi = _aabb(target, T)
        d = approach_direction(base, target, action, face)
        assert np.linalg.norm(d) == pytest.approx(1.0)
        if face is None:
            assert np.allclose(d, [0, 0, -1])
            assert np.allclose(T[:2, 3], 0)
        if action == "stack":
            assert lo[2] == pytest.approx(hb[2], abs=1e-12)  # resting on the top face
        elif action == "insert":
            assert lo[2] == pytest.approx(get_block(base).hole.floor_z, abs=1e-12)
            assert hi[2] > hb[2]  # sticks out to be grasped
        elif action == "combine":
            assert lo[2] == pytest.approx(get_block(base).slot.floor_z, abs=1e-12)
        else:
            n = FACE_NORMALS[face]
            assert lo[2] == pytest.approx(-hb[2], abs=1e-12)  # same support plane
            axis = int(np.argmax(np.abs(n)))
            near = lo[axis] if n[axis] > 0 else -hi[axis]
            assert near - hb[axis] == pytest.approx(SIDE_GAP, abs=1e-12)
            assert np.allclose(d, -n)


# --- view-dependent poses -------------------------------------------------------------------


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0, 0, 1.0])) -> np.ndarray:
    """T_world_cam (OpenCV axes: x right, y down, z forward)."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), eye)


@pytest.mark.parametrize("yaw", [0.0, 0.3, 2.0, -2.8])
@pytest.mark.parametrize("base", ["cube", "bar", "hole_block", "cylinder", "slot_block"])
def test_side_words_follow_the_camera(base: str, yaw: float) -> None:
    T_world_base = make_transform(rot_z(yaw), [0.5, 0.1, get_block(base).size[2] / 2])
    eye = np.array([0.5, -0.5, 0.5])
    T_world_cam = _look_at(eye, T_world_base[:3, 3])
    view, right = T_world_cam[:3, 2], T_world_cam[:3, 0]
    to_cam = eye - T_world_base[:3, 3]
    to_cam[2] = 0
    to_cam /= np.linalg.norm(to_cam)
    expected = {"front": to_cam, "back": -to_cam, "right": right, "left": -right}
    for action in SIDE_ACTIONS:
        T_wa = assembly_pose(base, "cube", action, T_world_base, view)
        offset = T_wa[:3, 3] - T_world_base[:3, 3]
        assert offset[2] == pytest.approx(get_block("cube").size[2] / 2 - get_block(base).size[2] / 2)
        offset[2] = 0
        cos = np.dot(offset / np.linalg.norm(offset), expected[action])
        assert cos > np.cos(np.radians(45.1)), (action, cos)
        # the same in camera coordinates, with and without an explicit camera right
        T_cam_base = invert(T_world_cam) @ T_world_base
        T_ca = assembly_pose(base, "cube", action, T_cam_base, np.array([0, 0, 1.0]),
                             cam_right_ref=np.array([1.0, 0, 0]))
        assert np.allclose(T_world_cam @ T_ca, T_wa, atol=1e-9)
        plan = plan_assembly(base, "cube", action, T_world_base, view, cam_right_ref=right)
        assert np.allclose(plan.T_ref_assembly, T_wa, atol=1e-9)
        assert np.allclose(plan.T_ref_assembly, plan.T_ref_base @ plan.T_base_assembly)
        assert plan.approach_ref[2] == pytest.approx(0, abs=1e-12)
        assert np.dot(plan.approach_ref, offset) < 0  # moving toward the base


def test_simple_view_faces() -> None:
    view = np.array([0, 1.0, 0])  # camera at −y looking along +y: right is +x
    assert side_face("front", np.eye(4), view) == "-y"
    assert side_face("back", np.eye(4), view) == "+y"
    assert side_face("right", np.eye(4), view) == "+x"
    assert side_face("left", np.eye(4), view) == "-x"
    f = view_frame(np.eye(4), view)
    assert np.allclose(f["right"], [1, 0, 0]) and np.allclose(f["front"], [0, -1, 0])
    # top-down camera: front from the camera right, or an error without it
    down = np.array([0, 0, -1.0])
    f = view_frame(np.eye(4), down, cam_right_ref=np.array([1.0, 0, 0]))
    assert np.allclose(f["front"], [0, -1, 0])
    with pytest.raises(ValidationError):
        view_frame(np.eye(4), down)
    with pytest.raises(ValidationError):
        view_frame(np.eye(4), np.zeros(3))
    with pytest.raises(ValidationError):
        assembly_pose("cube", "cube", "stack", np.ones((4, 4)), view)


def _adds(type_name: str, T_a: np.ndarray, T_b: np.ndarray) -> float:
    V = get_block(type_name).mesh.vertices
    A = V @ T_a[:3, :3].T + T_a[:3, 3]
    B = V @ T_b[:3, :3].T + T_b[:3, 3]
    return float(np.sqrt(((A[:, None] - B[None]) ** 2).sum(-1)).min(1).max())


@pytest.mark.parametrize("base,target,action", [
    ("cube", "bar", "stack"), ("hole_block", "bar", "stack"), ("hole_block", "peg", "insert"),
    ("slot_block", "tongue", "combine"), ("cylinder", "bar", "stack"), ("cube", "bar", "right"),
    ("bar", "cube", "front"), ("cylinder", "slot_block", "back"), ("hole_block", "tongue", "left"),
])
def test_assembly_pose_is_invariant_to_base_symmetry(base: str, target: str, action: str) -> None:
    T_ref_base = make_transform(rot_z(0.7) @ rot_x(0.1), [0.1, -0.2, 0.6])
    view = np.array([0.3, 0.9, -0.4])
    up = T_ref_base[:3, 2]
    ref = assembly_pose(base, target, action, T_ref_base, view, up_ref=up)
    for S in get_block(base).symmetry_transforms(12):
        got = assembly_pose(base, target, action, T_ref_base @ S, view, up_ref=up)
        assert np.allclose(got[:3, 3], ref[:3, 3], atol=1e-9)
        assert _adds(target, got, ref) < 0.05 * MM


def test_up_ref_fixes_flipped_base_representatives() -> None:
    # A cube whose estimated frame has z pointing sideways: with up_ref the stack goes on top.
    T_world_base = make_transform(rot_x(np.pi / 2), [0, 0, 0.02])
    view = np.array([0, 1.0, -1.0])
    up = np.array([0, 0, 1.0])
    T = assembly_pose("cube", "bar", "stack", T_world_base, view, up_ref=up)
    assert np.allclose(T[:3, 3], [0, 0, 0.02 + 0.02 + 0.01])
    assert np.allclose(T[:3, 2], up)
    C = canonical_base_pose("cube", T_world_base, view, up_ref=up)
    assert np.allclose(C[:3, 2], up) and np.allclose(C[:3, 0], [1, 0, 0])
    # A flipped bar (z down) also gets its target on top with up_ref.
    T_flip = make_transform(rot_y(np.pi), [0, 0, 0.01])
    T = assembly_pose("bar", "cube", "stack", T_flip, view, up_ref=up)
    assert T[2, 3] == pytest.approx(0.01 + 0.01 + 0.02)
    # Without up_ref, the base's own +z is the top.
    T = assembly_pose("bar", "cube", "stack", T_flip, view)
    assert T[2, 3] == pytest.approx(0.01 - 0.03)


def test_ground_truth_in_camera_frame() -> None:
    T_cam_base = make_transform(rot_x(2.2) @ rot_z(0.4), [0.02, 0.05, 0.55])
    view, right = np.array([0, 0, 1.0]), np.array([1.0, 0, 0])
    for base, target, action in [("hole_block", "peg", "insert"), ("slot_block", "tongue", "combine"),
                                 ("bar", "cube", "left")]:
        plan = plan_assembly(base, target, action, T_cam_base, view, cam_right_ref=right)
        assert np.allclose(plan.T_ref_assembly, plan.T_ref_base @ T_base_assembly(base, target, action, plan.face))
        # the canonical base pose is the same physical pose
        assert _adds(base, plan.T_ref_base, T_cam_base) < 0.05 * MM
        assert np.allclose(plan.approach_ref, plan.T_ref_base[:3, :3] @ approach_direction(base, target, action, plan.face))


# --- PyBullet -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim():
    cid = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.81, physicsClientId=cid)
    p.setPhysicsEngineParameter(fixedTimeStep=1 / 240, numSolverIterations=50, physicsClientId=cid)
    plane = p.createMultiBody(0, p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
    p.changeDynamics(plane, -1, lateralFriction=1.0, physicsClientId=cid)
    yield cid, plane
    p.disconnect(cid)


def _min_distance(cid: int, a: int, b: int, within: float = 2 * MM) -> float:
    pts = p.getClosestPoints(a, b, within, physicsClientId=cid)
    return min((q[8] for q in pts), default=np.inf)


def _contacts(cid: int, a: int, b: int) -> list[float]:
    return [q[8] for q in p.getContactPoints(a, b, physicsClientId=cid)]


def test_every_valid_assembly_rests_in_contact(sim) -> None:
    cid, plane = sim
    yaw_tilt = make_transform(rot_z(0.4), [0.2, -0.1, 0])
    failures = []
    for k, (base, target, action) in enumerate(COMBOS):
        face = FACES[k % 4] if action in SIDE_ACTIONS else None
        bs, ts = get_block(base), get_block(target)
        T_wb = yaw_tilt @ make_transform(t=[0, 0, bs.size[2] / 2])
        T_wt = T_wb @ T_base_assembly(base, target, action, face)
        b = create_block_body(cid, bs, (0.8, 0.1, 0.1, 1), T_wb)
        t = create_block_body(cid, ts, (0.1, 0.8, 0.1, 1), T_wt)
        # Geometry as placed: touching (vertical fits) or SIDE_GAP away (side actions).
        d_base = _min_distance(cid, t, b)
        d_plane = _min_distance(cid, t, plane)
        ok = -0.05 * MM <= d_base <= 0.5 * MM and d_plane >= -0.05 * MM
        # Dynamics: contacts form on the first steps (Bullet finds compound contacts while
        # stepping); the penetration stays within 0.5 mm for the whole 2 s.
        support = plane if face is not None else b
        worst = np.inf
        for step in range(480):
            p.stepSimulation(physicsClientId=cid)
            if step % 20 == 19 or step < 5:
                dist = _contacts(cid, t, support) + _contacts(cid, b, plane)
                worst = min([worst] + dist)
        final = _contacts(cid, t, support)
        ok &= bool(final) and worst >= -0.5 * MM
        T1 = get_block_pose(cid, t, ts)
        moved = np.linalg.norm(T1[:3, 3] - T_wt[:3, 3])
        turned = np.degrees(rotation_distance(T1[:3, :3], T_wt[:3, :3]))
        base_moved = np.linalg.norm(get_block_pose(cid, b, bs)[:3, 3] - T_wb[:3, 3])
        ok &= moved < 1 * MM and turned < 1.0 and base_moved < 1 * MM
        if not ok:
            failures.append((base, target, action, face, d_base, worst, len(final), moved, turned, base_moved))
        p.removeBody(t, physicsClientId=cid)
        p.removeBody(b, physicsClientId=cid)
    assert not failures, failures[:5]


@pytest.mark.parametrize("base,target", [("hole_block", "peg"), ("slot_block", "tongue")])
def test_fits_leave_the_clearance(sim, base: str, target: str) -> None:
    cid, _ = sim
    action = "insert" if target == "peg" else "combine"
    T_wb = make_transform(t=[0, 0, get_block(base).size[2] / 2])
    b = create_block_body(cid, get_block(base), (1, 1, 1, 1), T_wb, static=True)
    # Shift the target sideways: the walls stop it after ~1 mm (half the diametral clearance).
    for shift, expect_contact in [(0.8 * MM, False), (1.2 * MM, True)]:
        T = T_wb @ T_base_assembly(base, target, action) @ make_transform(t=[shift, 0, 0.5 * MM])
        t = create_block_body(cid, get_block(target), (1, 1, 1, 1), T)
        p.performCollisionDetection(physicsClientId=cid)
        d = _min_distance(cid, t, b, within=5 * MM)
        assert (d < 0) == expect_contact, (shift, d)
        p.removeBody(t, physicsClientId=cid)
    p.removeBody(b, physicsClientId=cid)


def test_body_pose_mass_and_friction(sim) -> None:
    cid, _ = sim
    spec = get_block("hole_block")
    T = make_transform(rot_z(0.3) @ rot_x(0.2), [0.1, 0.2, 0.3])
    body = create_block_body(cid, spec, (0.2, 0.3, 0.9, 1.0), T)
    assert np.allclose(get_block_pose(cid, body, spec), T, atol=1e-7)
    info = p.getDynamicsInfo(body, -1, physicsClientId=cid)
    assert info[0] == pytest.approx(spec.mass)
    assert info[1] == pytest.approx(1.0)
    assert np.allclose(info[2], np.diag(spec.mass_properties.inertia), rtol=1e-6)
    assert np.allclose(info[3], spec.mass_properties.com, atol=1e-9)
    T2 = make_transform(rot_y(0.5), [0.0, -0.1, 0.2])
    set_block_pose(cid, body, spec, T2)
    assert np.allclose(get_block_pose(cid, body, spec), T2, atol=1e-7)
    static = create_block_body(cid, get_block("cube"), (1, 1, 1, 1), make_transform(t=[1, 1, 1]), static=True)
    assert p.getDynamicsInfo(static, -1, physicsClientId=cid)[0] == 0.0
    p.removeBody(body, physicsClientId=cid)
    p.removeBody(static, physicsClientId=cid)
    with pytest.raises(ValidationError):
        create_block_body(cid, spec, (1, 1, 1), T)


def test_bodies_stay_in_their_own_client() -> None:
    a, b = p.connect(p.DIRECT), p.connect(p.DIRECT)
    try:
        create_block_body(a, get_block("peg"), (1, 1, 1, 1), np.eye(4))
        assert p.getNumBodies(physicsClientId=a) == 1
        assert p.getNumBodies(physicsClientId=b) == 0
    finally:
        p.disconnect(a)
        p.disconnect(b)

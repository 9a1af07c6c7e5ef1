"""Clearance of a motion plan from the support plane and the base block, computed from the
robot model alone (no planner's collision checker), for the motion conformance suite.

What is checked, at every sample of every trajectory of a plan (world = robot base frame, m;
poses from forward kinematics of :func:`cell.core.robot.kinematics.load_pinocchio_model`):

* **Gripper points** — a grid of points inside the solid parts of the gripper, in the TCP
  frame: the gripper body box (:data:`cell.core.robot.gripper.BODY_SIZE`, every
  :data:`BODY_STEP`), each finger (the part of pad and knuckle both cover: the pad's width,
  :data:`~cell.core.robot.gripper.PAD_SIZE` thickness less the knuckle's recess, from the pad's
  tip up to the body, every :data:`FINGER_STEP`) at the last commanded opening (fully open
  before the plan's first gripper command), and the TCP. Each must stay at least
  :data:`GRIPPER_PLANE_MARGIN` above the support plane, and outside the base block's bounding
  box, except in the *final approach* (the last trajectory before the plan's last opening of
  the gripper: the release) and the *retreat* (the first trajectory after it), which
  legitimately end with the fingers at the base.
* **Arm links** — the origins of :data:`LINK_FRAMES` (on the joint axes, inside the link
  shells) must stay at least :data:`LINK_CLEARANCE` above the support plane and that far from
  the base block's box, everywhere.

The support plane is the plane under the base block's bottom face (the block in its canonical
pose, :func:`cell.core.blocks.identify.canonical_pose`); the target's bottom face gives a
second plane, and a point's height is the lower of the two. The held target block itself is not
checked. All points lie inside the solids, so what is flagged is a certain collision; grazing
contacts between the sample points or between samples are not seen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.blocks.catalog import get_block
from cell.core.blocks.identify import canonical_pose
from cell.core.data import MotionPlan
from cell.core.robot import description as desc
from cell.core.robot import gripper as g

GRIPPER_PLANE_MARGIN = 0.001
"""Smallest height (m) of a gripper point above the support plane."""
LINK_CLEARANCE = 0.05
"""Smallest distance (m) of an arm link's origin from the support plane and the base block's
box: the iiwa's link shells reach about 0.06 m or more from these points."""
LINK_FRAMES: tuple[str, ...] = ("iiwa_link_3", "iiwa_link_4", "iiwa_link_5", "iiwa_link_6", "iiwa_link_7",
                                desc.FLANGE)
"""Arm frames whose origins are checked (the shoulder's, near the robot's mount, are not)."""
FINGER_STEP = 0.01
"""Spacing (m) of the finger points."""
BODY_STEP = 0.025
"""Spacing (m) of the gripper body points."""


def _grid(lo: np.ndarray, hi: np.ndarray, step: float) -> np.ndarray:
    axes = [np.linspace(a, b, max(2, int(np.ceil((b - a) / step)) + 1)) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def gripper_points(width: float) -> np.ndarray:
    """N×3 points (TCP frame, m) inside the gripper's solid parts with the fingers opened to
    ``width`` (m): the body, both fingers and the TCP (see the module docstring)."""
    bx, by, bz = g.BODY_SIZE
    body = _grid(np.array([-bx / 2, -by / 2, -g.TCP_OFFSET]), np.array([bx / 2, by / 2, -g.TCP_OFFSET + bz]),
                 BODY_STEP)
    px, pt, pz = g.PAD_SIZE
    w = min(max(float(width), 0.0), g.STROKE) / 2.0
    z_lo, z_hi = -g.TCP_OFFSET + bz, pz / 2.0  # from the body down to the pad's tip
    fingers = []
    for s in (1.0, -1.0):
        y0, y1 = s * (w + g.KNUCKLE_RECESS), s * (w + pt)
        fingers.append(_grid(np.array([-px / 2, min(y0, y1), z_lo]), np.array([px / 2, max(y0, y1), z_hi]),
                             FINGER_STEP))
    return np.vstack([body, *fingers, np.zeros((1, 3))])


def box_distance(points: np.ndarray, T_world_box: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Signed distance (m) of world ``points`` (N×3) to the box of half extents ``half`` (3,)
    at ``T_world_box`` (4×4): positive outside, negative inside."""
    p = (np.asarray(points) - T_world_box[:3, 3]) @ T_world_box[:3, :3]
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


@dataclass(frozen=True)
class SupportPlane:
    """A plane through ``point`` with unit upward ``normal`` (world, m)."""

    point: np.ndarray
    normal: np.ndarray

    @classmethod
    def under(cls, block_type: str, T_world_block: np.ndarray) -> "SupportPlane":
        """The plane of the block's bottom face, the block in its canonical (upright) pose."""
        spec = get_block(block_type)
        T = canonical_pose(spec, np.asarray(T_world_block, dtype=np.float64))
        n = T[:3, 2] / np.linalg.norm(T[:3, 2])
        return cls(T[:3, 3] - n * spec.half_extents[2], n)

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height (m) of world ``points`` (N×3) above the plane."""
        return (np.asarray(points) - self.point) @ self.normal


@dataclass(frozen=True)
class PlanClearance:
    """The smallest clearances (m) a plan keeps, and its first violation.

    ``gripper_plane``: lowest gripper point above the support plane; ``link_plane``: lowest arm
    link origin above it; ``gripper_base``: nearest gripper point to the base block's box outside
    the final approach and the retreat (negative: inside); ``link_base``: nearest link origin to
    that box; ``violation``: where the first rule was broken (step label, time, what), or None."""

    gripper_plane: float
    link_plane: float
    gripper_base: float
    link_base: float
    violation: str | None


def plan_clearance(plan: MotionPlan, T_world_base: np.ndarray, base_type: str, T_world_target: np.ndarray,
                   target_type: str) -> PlanClearance:
    """Check every trajectory of ``plan`` against the support plane and the base block at
    ``T_world_base`` (4×4, m; the target at ``T_world_target`` gives the second plane), as the
    module docstring describes."""
    import pinocchio as pin

    from cell.core.testing._util import robot_model

    model, data = robot_model()
    planes = [SupportPlane.under(base_type, T_world_base), SupportPlane.under(target_type, T_world_target)]
    base = get_block(base_type)
    T_base = np.asarray(T_world_base, dtype=np.float64)
    tcp_id = model.getFrameId(desc.TCP)
    link_ids = [model.getFrameId(f) for f in LINK_FRAMES]

    # the opening in force during each step, and the trajectories either side of the release
    steps = list(plan.steps)
    widths, w, k_open = [], g.STROKE, None
    for k, s in enumerate(steps):
        if s.gripper is not None:
            if s.gripper.width > w + 1e-6:
                k_open = k
            w = s.gripper.width
        widths.append(w)
    exempt: set[int] = set()
    if k_open is not None:
        moves = [k for k, s in enumerate(steps) if s.trajectory is not None]
        exempt.update([k for k in moves if k < k_open][-1:] + [k for k in moves if k > k_open][:1])

    worst = {"gripper_plane": np.inf, "link_plane": np.inf, "gripper_base": np.inf, "link_base": np.inf}
    violation: str | None = None
    for k, step in enumerate(steps):
        tr = step.trajectory
        if tr is None:
            continue
        pts_tcp = gripper_points(widths[k])
        for i in range(tr.q.shape[0]):
            pin.framesForwardKinematics(model, data, tr.q[i])
            T_tcp = data.oMf[tcp_id].homogeneous
            P = pts_tcp @ T_tcp[:3, :3].T + T_tcp[:3, 3]
            L = np.array([data.oMf[j].translation for j in link_ids])
            now = {"gripper_plane": min(float(pl.height(P).min()) for pl in planes),
                   "link_plane": min(float(pl.height(L).min()) for pl in planes),
                   "link_base": float(box_distance(L, T_base, base.half_extents).min())}
            if k not in exempt:
                now["gripper_base"] = float(box_distance(P, T_base, base.half_extents).min())
            for key, v in now.items():
                worst[key] = min(worst[key], v)
            if violation is None:
                gb = now.get("gripper_base", np.inf)
                rules = ((now["gripper_plane"] < GRIPPER_PLANE_MARGIN,
                          f"a gripper point {now['gripper_plane'] * 1000:.1f} mm above the support plane "
                          f"(at least {GRIPPER_PLANE_MARGIN * 1000:.0f} mm)"),
                         (now["link_plane"] < LINK_CLEARANCE,
                          f"an arm link origin {now['link_plane'] * 1000:.0f} mm above the support plane "
                          f"(at least {LINK_CLEARANCE * 1000:.0f} mm)"),
                         (now["link_base"] < LINK_CLEARANCE,
                          f"an arm link origin {now['link_base'] * 1000:.0f} mm from the base block "
                          f"(at least {LINK_CLEARANCE * 1000:.0f} mm)"),
                         (gb < 0.0, f"a gripper point {-gb * 1000:.1f} mm inside the base block"))
                what = next((m for bad, m in rules if bad), None)
                if what is not None:
                    violation = f"{step.label} at t = {tr.t[i]:.2f} s: {what}"
    return PlanClearance(violation=violation, **{k: float(v) for k, v in worst.items()})

"""The robot's own collision geometry, from the project URDF: the convex hulls of the iiwa link
meshes, the gripper body and the camera housing, each attached to its arm joint.

Loaded with ``pinocchio.buildGeomFromUrdf`` (coal reads the link meshes) on the same URDF and
hand-eye transform as the planning model, reduced the same way (fingers locked), and
convexified (``buildConvexRepresentation``) so GJK / EPA give exact distances and penetrations.
The fingers are not taken from the URDF: their pads and knuckles move with the commanded
opening, which :class:`~cell.plugins.motion.pinocchio.collision.CollisionChecker` sets per query.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cell.core.robot import description as desc
from cell.core.robot import gripper
from cell.core.robot.description import FINGER_JOINT_NAMES, robot_urdf_path

LINKS: tuple[str, ...] = tuple(f"iiwa_link_{i}" for i in range(8))
"""The arm links, base first."""
HAND: tuple[str, ...] = (desc.GRIPPER_BODY, desc.CAMERA)
"""The rigid parts of the hand that the URDF gives shapes for (the gripper body; the camera
housing, named after the optical frame it hangs from)."""


@dataclass(frozen=True)
class LinkShape:
    """One convex part of the robot: ``name`` (its link), ``joint`` (the arm joint it moves
    with, 0 = fixed to the base), ``placement`` (its pose in that joint's frame) and ``geometry``
    (a coal shape: a convex hull or a box)."""

    name: str
    joint: int
    placement: pin.SE3
    geometry: object


def load_link_shapes(T_flange_cam: np.ndarray | None = None) -> tuple[LinkShape, ...]:
    """The convex link and hand shapes of the 7-joint planning model (see the module
    docstring), in the order :data:`LINKS` then :data:`HAND`."""
    path = str(robot_urdf_path(T_flange_cam))
    full = pin.buildModelFromUrdf(path)
    geom = pin.buildGeomFromUrdf(full, path, pin.GeometryType.COLLISION)
    q_ref = pin.neutral(full)
    lock = []
    for name in FINGER_JOINT_NAMES:
        jid = full.getJointId(name)
        q_ref[full.joints[jid].idx_q] = gripper.finger_position(gripper.STROKE)
        lock.append(jid)
    reduced, rgeom = pin.buildReducedModel(full, geom, lock, q_ref)
    by_link: dict[str, LinkShape] = {}
    for obj in rgeom.geometryObjects:
        link = reduced.frames[obj.parentFrame].name
        if link not in LINKS + HAND:
            continue
        shape = obj.geometry
        if hasattr(shape, "buildConvexRepresentation"):  # a mesh: its convex hull
            shape.buildConvexRepresentation(False)
            shape = shape.convex
        by_link[link] = LinkShape(link, int(obj.parentJoint), pin.SE3(obj.placement), shape)
    missing = [n for n in LINKS + HAND if n not in by_link]
    if missing:
        raise RuntimeError(f"the robot URDF has no collision geometry for {missing}")
    return tuple(by_link[n] for n in LINKS + HAND)

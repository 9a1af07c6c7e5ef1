"""Pinocchio models of the robot built from the one project URDF.

The arm model (``lock_fingers=True``, the default) has the 7 arm joints only (``nq = 7``, joint
order :data:`cell.core.robot.limits.JOINT_NAMES`): the two finger joints are locked at a given
opening, which is what IK and planning need. With ``lock_fingers=False`` the model has 9
coordinates: the arm's then the left and right finger positions (m, half the opening each).
Its limits (position, ``velocityLimit``, ``effortLimit``) are the project's table, written
into the URDF by :mod:`cell.core.robot.description`.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cell.core.robot import gripper
from cell.core.robot.description import FINGER_JOINT_NAMES, robot_urdf_path


def load_pinocchio_model(T_flange_cam: np.ndarray | None = None, *, lock_fingers: bool = True,
                         finger_width: float = gripper.STROKE) -> pin.Model:
    """The robot's Pinocchio model (fixed base at ``iiwa_link_0``).

    ``T_flange_cam``: hand-eye transform (4×4, m) of the camera frame, default
    :func:`cell.core.robot.description.default_T_flange_cam`. ``finger_width``: the opening
    (m) the fingers are locked at when ``lock_fingers``.
    """
    full = pin.buildModelFromUrdf(str(robot_urdf_path(T_flange_cam)))
    if not lock_fingers:
        return full
    q_ref = pin.neutral(full)
    s = gripper.finger_position(finger_width)
    lock = []
    for name in FINGER_JOINT_NAMES:
        jid = full.getJointId(name)
        q_ref[full.joints[jid].idx_q] = s
        lock.append(jid)
    return pin.buildReducedModel(full, lock, q_ref)


def frame_pose(model: pin.Model, data: pin.Data, q: np.ndarray, frame: str) -> np.ndarray:
    """World (= base) pose T_base_frame (4×4, m) of ``frame`` at configuration ``q`` (rad; and
    m for finger joints in the full model). Updates ``data``."""
    pin.framesForwardKinematics(model, data, np.asarray(q, dtype=np.float64))
    return np.array(data.oMf[model.getFrameId(frame)].homogeneous)

"""The robot: iiwa 14 R820 with a Robotiq 2F-140 and an eye-in-hand D435i; model files and limits.

* :mod:`cell.core.robot.limits` — the project's joint limit table (never the URDF's).
* :mod:`cell.core.robot.gripper` — the 2F-140 parallel-jaw proxy's numbers.
* :mod:`cell.core.robot.description` — the generated URDF, frame names, hand-eye, ``HOME_Q``.
* :mod:`cell.core.robot.kinematics` — Pinocchio models from that URDF (imports pinocchio).
"""

from cell.core.robot.description import (
    ARM_JOINT_NAMES,
    CAMERA,
    FINGER_JOINT_NAMES,
    FLANGE,
    HOME_Q,
    TCP,
    default_T_flange_cam,
    robot_urdf_path,
)
from cell.core.robot.limits import JOINT_NAMES, iiwa14_limits, iiwa14_torque_limits

__all__ = [
    "ARM_JOINT_NAMES", "CAMERA", "FINGER_JOINT_NAMES", "FLANGE", "HOME_Q", "TCP",
    "default_T_flange_cam", "robot_urdf_path", "JOINT_NAMES", "iiwa14_limits", "iiwa14_torque_limits",
]

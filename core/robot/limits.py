"""The project's own limit table of the KUKA LBR iiwa 14 R820.

Positions and velocities are KUKA's datasheet values (as collected in lbr_description's model
specification test); accelerations are Drake's per-joint estimates (``drake:acceleration``,
not a KUKA specification); torques are KUKA's (as in Drake's URDF). URDF limit fields shipped
with public models (pybullet_data: effort 300, velocity 10) are placeholders and are never
read: every consumer (URDF generation, Pinocchio, PyBullet motor forces, TOPP-RA, the safety
guard) takes its limits from here.

Units: rad, rad/s, rad/s², N·m. Joint order A1..A7 = ``iiwa_joint_1`` .. ``iiwa_joint_7``.
"""

from __future__ import annotations

import numpy as np

from cell.core.data import JointLimits

JOINT_NAMES: tuple[str, ...] = tuple(f"iiwa_joint_{i}" for i in range(1, 8))
"""Arm joint names, A1..A7, as used by the generated URDF, Pinocchio, PyBullet and drivers."""

_POSITION_DEG = np.array([170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0])
_VELOCITY_DEG = np.array([85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0])

POSITION_UPPER: np.ndarray = np.deg2rad(_POSITION_DEG)
"""Upper position limits (rad); the lower limits are their negatives."""
POSITION_LOWER: np.ndarray = -POSITION_UPPER
VELOCITY: np.ndarray = np.deg2rad(_VELOCITY_DEG)
"""Maximum joint speeds (rad/s)."""
ACCELERATION: np.ndarray = np.array([8.57, 8.57, 8.74, 11.36, 12.23, 15.72, 15.72])
"""Maximum joint accelerations (rad/s², Drake's estimates)."""
TORQUE: np.ndarray = np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0])
"""Maximum joint torques (N·m)."""

for _a in (POSITION_UPPER, POSITION_LOWER, VELOCITY, ACCELERATION, TORQUE):
    _a.setflags(write=False)


def iiwa14_limits() -> JointLimits:
    """The iiwa 14 R820 limits as a :class:`JointLimits` (rad, rad/s, rad/s²)."""
    return JointLimits(names=JOINT_NAMES, lower=POSITION_LOWER, upper=POSITION_UPPER,
                       velocity=VELOCITY, acceleration=ACCELERATION)


def iiwa14_torque_limits() -> np.ndarray:
    """Maximum joint torques (N·m), in :data:`JOINT_NAMES` order (a fresh writable copy)."""
    return TORQUE.copy()

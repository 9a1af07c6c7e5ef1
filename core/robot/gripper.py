"""Robotiq 2F-140 parallel-jaw proxy: the numbers every gripper model and driver shares.

The real 2F-140 is an underactuated 4-bar linkage whose pads stay parallel; with flat pads it
behaves as a parallel gripper. The project models it as two mirrored prismatic fingers, each
moving its pad's inner face from the gripper's centre plane outwards by ``width / 2``.

Not modelled: the ≈24 mm travel of the pad centres along the approach axis while closing (the
proxy's TCP stays at :data:`TCP_OFFSET` for every width).

Units: metres, m/s, newtons. Datasheet values are unverified vendor figures.
"""

from __future__ import annotations

STROKE: float = 0.140
"""Maximum opening between the pad faces (m); 0 is fully closed."""
SPEED_MIN: float = 0.030
"""Slowest closing speed of the pads relative to each other (m/s)."""
SPEED_MAX: float = 0.250
"""Fastest closing speed (m/s)."""
FORCE_MIN: float = 10.0
"""Smallest grip force (N)."""
FORCE_MAX: float = 125.0
"""Largest grip force (N)."""

BODY_SIZE: tuple[float, float, float] = (0.070, 0.150, 0.125)
"""Gripper body box (x, y, z) in the flange frame (m); it spans z ∈ [0, BODY_SIZE[2]]."""
PAD_SIZE: tuple[float, float, float] = (0.027, 0.0075, 0.065)
"""Finger pad box: width along the tool x axis, thickness along the closing (y) axis, length
along the approach (z) axis (m)."""
KNUCKLE_LENGTH: float = 0.030
"""Length (m) along the approach axis of the finger part between the body and the pad."""
KNUCKLE_RECESS: float = 0.003
"""How far (m) the knuckle's inner face sits behind the pad face, so only pads touch."""
TCP_OFFSET: float = BODY_SIZE[2] + KNUCKLE_LENGTH + PAD_SIZE[2] / 2.0
"""Distance (m) from the flange to the TCP along the tool z axis: the pads' centre."""
FINGER_TIP_OFFSET: float = BODY_SIZE[2] + KNUCKLE_LENGTH + PAD_SIZE[2]
"""Distance (m) from the flange to the finger tips along the tool z axis."""

BODY_MASS: float = 0.85
"""Mass of the gripper body (kg); with both fingers about 1 kg like the real unit."""
FINGER_MASS: float = 0.06
"""Mass of one finger (kg)."""


def finger_position(width: float) -> float:
    """Finger joint position (m) for an opening ``width`` (m) between the pads, clipped to the
    stroke. Both finger joints take this value."""
    return min(max(float(width), 0.0), STROKE) / 2.0


def width_from_fingers(left: float, right: float) -> float:
    """Opening (m) between the pads given the two finger joint positions (m)."""
    return float(left) + float(right)

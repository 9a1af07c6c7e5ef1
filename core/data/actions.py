"""Canonical names of the seven assembly actions of the LanPose paper."""

ACTIONS: tuple[str, ...] = (
    "insert",       # insert the target into the base's hole
    "combine",      # combine the target with the base (slot / interlocking fit)
    "stack",        # stack the target on top of the base
    "front",        # assemble the target to the front of the base
    "right",        # ... to the right of the base
    "left",         # ... to the left of the base
    "back",         # ... to the back of the base
)

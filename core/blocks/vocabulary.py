"""Names people use for the block types and colours. Instructions are generated from, and
parsed against, these words.

Type ids are stable identifiers (also the BOP ``obj_id`` order, 1-based); the first name of
each list is the canonical noun.
"""

from __future__ import annotations

from cell.core.errors import ValidationError

BLOCK_TYPES: tuple[str, ...] = (
    "cube",        # 01  40 mm cube
    "bar",         # 02  80 × 40 × 20 mm cuboid
    "cylinder",    # 03  ø40 × 40 mm
    "hole_block",  # 04  60 × 60 × 40 mm block with a round blind hole (10 mm floor)
    "peg",         # 05  ø20 × 50 mm peg that fits the hole with ≤ 2 mm clearance
    "slot_block",  # 06  block with a rectangular slot (U channel) open at the top
    "tongue",      # 07  plate that slides into the slot
)

TYPE_NOUNS: dict[str, tuple[str, ...]] = {
    "cube": ("cube", "square block", "box"),
    "bar": ("bar", "cuboid", "brick", "long block"),
    "cylinder": ("cylinder", "round block", "drum"),
    "hole_block": ("block with the hole", "holed block", "block with a hole", "socket"),
    "peg": ("peg", "pin", "rod", "stick"),
    "slot_block": ("block with the slot", "slotted block", "channel block", "block with a groove"),
    "tongue": ("tongue", "plate", "tab", "key"),
}

COLORS: dict[str, tuple[int, int, int]] = {
    "red": (200, 30, 30),
    "green": (40, 160, 60),
    "blue": (35, 75, 200),
    "yellow": (235, 200, 30),
    "purple": (130, 50, 160),
    "orange": (240, 120, 20),
    "white": (230, 230, 225),
}
"""Colour name → nominal sRGB (0..255) used by the renderer."""

COLOR_SYNONYMS: dict[str, tuple[str, ...]] = {
    "red": ("red", "crimson"),
    "green": ("green",),
    "blue": ("blue", "navy"),
    "yellow": ("yellow", "golden"),
    "purple": ("purple", "violet"),
    "orange": ("orange",),
    "white": ("white", "ivory"),
}


class UnknownBlockError(ValidationError):
    """A block type name that is not in :data:`BLOCK_TYPES`."""


class UnknownColorError(ValidationError):
    """A colour name that is not in :data:`COLORS`."""


def check_type(name: str) -> str:
    """Return ``name`` if it is a block type, else raise :class:`UnknownBlockError`."""
    if name not in BLOCK_TYPES:
        raise UnknownBlockError(f"unknown block type {name!r}; known: {', '.join(BLOCK_TYPES)}",
                                field="type", value=name)
    return name


def check_color(name: str) -> str:
    """Return ``name`` if it is a colour, else raise :class:`UnknownColorError`."""
    if name not in COLORS:
        raise UnknownColorError(f"unknown colour {name!r}; known: {', '.join(COLORS)}",
                                field="color", value=name)
    return name


def type_id(name: str) -> int:
    """1-based BOP object id of a block type."""
    return BLOCK_TYPES.index(check_type(name)) + 1

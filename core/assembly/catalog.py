"""The assembly catalogue: which (base, target, action) triples are valid and where the target
goes, as the relative transform ``T_base_assembly`` (pose of the target's block frame in the
base's block frame, 4×4, metres).

Rules (the target is always axis-aligned with the base, identity rotation):

* ``insert``: the base has a hole and the target is a peg whose diameter is smaller than the
  hole by 0 < c ≤ 2 mm. The hole is blind; the peg stands on the hole floor, on the hole axis.
* ``combine``: the base has a slot and the target is a tongue thinner than the slot by
  0 < c ≤ 2 mm and no longer than it. The tongue stands on the slot floor, centred.
* ``stack``: the base's top is flat and at least :data:`MIN_STACK_TOP` wide (not a peg, not a
  tongue), and the target's bottom bridges every opening of the base's top with a rim of
  :data:`MIN_BRIDGE_RIM` each side (so a peg does not go onto a hole, a tongue not onto a
  slot: those are ``insert`` / ``combine``). The target rests centred on the top face.
* ``front`` / ``right`` / ``left`` / ``back``: any pair. The target stands on the base's support
  plane (bottom faces coplanar), centred on one of the base's four side faces (±x, ±y) with a
  gap of :data:`SIDE_GAP`. Which face is which word depends on the viewer, see
  :mod:`cell.core.assembly.transforms`; here faces are named ``'+x'``, ``'-x'``, ``'+y'``,
  ``'-y'`` (outward normal in the base frame).

Vertical contacts (stack, insert, combine) are exact touching (0 gap).
"""

from __future__ import annotations

import numpy as np

from cell.core.blocks.catalog import BlockSpec, get_block
from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.data.actions import ACTIONS
from cell.core.errors import ValidationError
from cell.core.geometry import make_transform

SIDE_ACTIONS: tuple[str, ...] = ("front", "right", "left", "back")
"""Actions that place the target beside the base; their face depends on the view."""

VERTICAL_ACTIONS: tuple[str, ...] = ("insert", "combine", "stack")
"""Actions whose final approach is straight down the base's −z."""

FACES: tuple[str, ...] = ("+x", "-x", "+y", "-y")
"""Side faces of a base, named by their outward normal in the base frame."""

FACE_NORMALS: dict[str, np.ndarray] = {
    "+x": np.array([1.0, 0.0, 0.0]), "-x": np.array([-1.0, 0.0, 0.0]),
    "+y": np.array([0.0, 1.0, 0.0]), "-y": np.array([0.0, -1.0, 0.0]),
}

SIDE_GAP = 0.3e-3
"""m, gap between the base's side face and the target for side actions."""

MAX_FIT_CLEARANCE = 2.0e-3
"""m, largest diametral clearance accepted for insert / combine."""

MIN_STACK_TOP = 30e-3
"""m, smallest width (min of x, y extents) of a base's top for stacking."""

MIN_BRIDGE_RIM = 3e-3
"""m, how far the target's bottom must reach past an opening of the base's top, each side."""


class InvalidAssemblyError(ValidationError):
    """The (base, target, action) triple is not a valid assembly; the message says why."""


def _check_action(action: str) -> str:
    if action not in ACTIONS:
        raise InvalidAssemblyError(f"unknown action {action!r}; known: {', '.join(ACTIONS)}",
                                   field="action", value=action)
    return action


def _footprint_min_width(spec: BlockSpec) -> float:
    """Narrowest width of the target's (solid) bottom face, m."""
    return float(min(spec.size[0], spec.size[1]))


def why_invalid(base_type: str, target_type: str, action: str) -> str | None:
    """``None`` if the triple is a valid assembly, else the reason (one sentence).

    Raises :class:`~cell.core.blocks.vocabulary.UnknownBlockError` for unknown block names and
    :class:`InvalidAssemblyError` for an unknown action.
    """
    base, target = get_block(base_type), get_block(target_type)
    _check_action(action)
    if action == "insert":
        if base.hole is None:
            return f"cannot insert into a {base.type}: it has no hole"
        if target.peg is None:
            return f"cannot insert a {target.type}: only a peg goes into a hole"
        c = base.hole.diameter - target.peg.diameter
        if not 0 < c <= MAX_FIT_CLEARANCE:
            return (f"peg ø{target.peg.diameter * 1e3:.1f} mm does not fit the ø{base.hole.diameter * 1e3:.1f} mm "
                    f"hole of the {base.type} (clearance {c * 1e3:.1f} mm, need 0 < c ≤ {MAX_FIT_CLEARANCE * 1e3:.0f} mm)")
        if target.peg.length <= base.hole.depth:
            return "the peg would disappear in the hole (shorter than the hole is deep)"
        return None
    if action == "combine":
        if base.slot is None:
            return f"cannot combine with a {base.type}: it has no slot"
        if target.tongue is None:
            return f"cannot combine a {target.type} with a slot: only a tongue fits a slot"
        c = base.slot.width - target.tongue.thickness
        if not 0 < c <= MAX_FIT_CLEARANCE:
            return (f"tongue {target.tongue.thickness * 1e3:.1f} mm thick does not fit the "
                    f"{base.slot.width * 1e3:.1f} mm slot (clearance {c * 1e3:.1f} mm)")
        if target.tongue.length > base.slot.length + 1e-9:
            return "the tongue is longer than the slot"
        return None
    if action == "stack":
        top = min(base.size[0], base.size[1])
        if top < MIN_STACK_TOP:
            return (f"cannot stack on a {base.type}: its top is {top * 1e3:.0f} mm wide, "
                    f"less than {MIN_STACK_TOP * 1e3:.0f} mm")
        if base.hole is not None:
            need = 2 * base.hole.circumradius + 2 * MIN_BRIDGE_RIM
            if _footprint_min_width(target) < need:
                return (f"a {target.type} would drop into the hole of the {base.type} "
                        f"(its bottom is narrower than {need * 1e3:.0f} mm); insert it instead")
        if base.slot is not None:
            need = base.slot.width + 2 * MIN_BRIDGE_RIM
            if target.size[0] < need:
                return (f"a {target.type} would drop into the slot of the {base.type} "
                        f"(narrower than {need * 1e3:.0f} mm across the slot)")
        return None
    return None  # side actions: any pair


def valid_actions(base_type: str, target_type: str) -> tuple[str, ...]:
    """Actions valid for the pair, in :data:`~cell.core.data.actions.ACTIONS` order."""
    return tuple(a for a in ACTIONS if why_invalid(base_type, target_type, a) is None)


def valid_combinations() -> list[tuple[str, str, str]]:
    """Every valid (base type, target type, action), in vocabulary × action order."""
    return [(b, t, a) for b in BLOCK_TYPES for t in BLOCK_TYPES for a in valid_actions(b, t)]


def check_assembly(base_type: str, target_type: str, action: str) -> None:
    """Raise :class:`InvalidAssemblyError` (with the reason) unless the triple is valid."""
    reason = why_invalid(base_type, target_type, action)
    if reason is not None:
        raise InvalidAssemblyError(reason, field="action", value=(base_type, target_type, action))


def _check_face(action: str, face: str | None) -> str | None:
    if action in SIDE_ACTIONS:
        if face not in FACES:
            raise InvalidAssemblyError(f"side action {action!r} needs face in {FACES}, got {face!r}",
                                       field="face", value=face)
        return face
    return None


def T_base_assembly(base_type: str, target_type: str, action: str, face: str | None = None) -> np.ndarray:
    """Pose of the assembled target's frame in the base's frame (4×4, metres).

    ``face`` (``'+x'``, ``'-x'``, ``'+y'``, ``'-y'``) is required for side actions and ignored
    otherwise. Raises :class:`InvalidAssemblyError` for an invalid triple.
    """
    check_assembly(base_type, target_type, action)
    face = _check_face(action, face)
    base, target = get_block(base_type), get_block(target_type)
    hb, ht = base.half_extents, target.half_extents
    if action == "insert":
        assert base.hole is not None
        t = [0.0, 0.0, base.hole.floor_z + ht[2]]
    elif action == "combine":
        assert base.slot is not None
        t = [0.0, 0.0, base.slot.floor_z + ht[2]]
    elif action == "stack":
        t = [0.0, 0.0, hb[2] + ht[2]]
    else:
        n = FACE_NORMALS[face]  # type: ignore[index]
        axis = int(np.argmax(np.abs(n)))
        t = n * (hb[axis] + SIDE_GAP + ht[axis])
        t[2] = -hb[2] + ht[2]
    return make_transform(np.eye(3), np.asarray(t, dtype=np.float64))


def approach_direction(base_type: str, target_type: str, action: str, face: str | None = None) -> np.ndarray:
    """Unit direction (3,) in the base frame along which the target travels in the final
    approach: ``(0, 0, −1)`` for stack / insert / combine, minus the face's outward normal
    (horizontal, toward the base) for side actions."""
    check_assembly(base_type, target_type, action)
    face = _check_face(action, face)
    if face is None:
        return np.array([0.0, 0.0, -1.0])
    return -FACE_NORMALS[face].copy()

"""The scene as the language generator sees it: block ids, types, colours and camera-frame positions."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Sequence

from cell.core.blocks.vocabulary import check_color, check_type
from cell.core.errors import ValidationError
from cell.core.language.errors import BlockNotInSceneError, DuplicateBlockIdError


@dataclass(frozen=True)
class SceneBlock:
    """One block of a scene.

    ``id``: the block's instance id (unique within a scene). ``type``: a name of
    :data:`~cell.core.blocks.vocabulary.BLOCK_TYPES`. ``color``: a name of
    :data:`~cell.core.blocks.vocabulary.COLORS`. ``position_cam``: the block centre in the
    OpenCV camera frame, metres (x right, y down, z forward, away from the camera); any
    3-sequence or array is accepted and stored as a tuple of floats.

    Raises :class:`~cell.core.blocks.vocabulary.UnknownBlockError`,
    :class:`~cell.core.blocks.vocabulary.UnknownColorError` or ``ValidationError``.
    """

    id: int
    type: str
    color: str
    position_cam: tuple[float, float, float]

    def __post_init__(self) -> None:
        if isinstance(self.id, bool) or not isinstance(self.id, numbers.Integral):
            raise ValidationError(f"block id must be an int, got {self.id!r}", field="id", value=self.id)
        object.__setattr__(self, "id", int(self.id))  # numpy integers become int
        check_type(self.type)
        check_color(self.color)
        try:
            pos = tuple(float(v) for v in self.position_cam)
        except (TypeError, ValueError):
            raise ValidationError(f"position_cam must be 3 numbers, got {self.position_cam!r}",
                                  field="position_cam", value=self.position_cam) from None
        if len(pos) != 3 or not all(math.isfinite(v) for v in pos):
            raise ValidationError(f"position_cam must be 3 finite numbers (metres), got {pos!r}",
                                  field="position_cam", value=pos)
        object.__setattr__(self, "position_cam", pos)


def check_scene(scene: Sequence[SceneBlock]) -> tuple[SceneBlock, ...]:
    """The scene as a tuple after checking element types and unique ids.

    Raises ``ValidationError`` or :class:`DuplicateBlockIdError`.
    """
    blocks = tuple(scene)
    seen: set[int] = set()
    for b in blocks:
        if not isinstance(b, SceneBlock):
            raise ValidationError(f"scene elements must be SceneBlock, got {type(b).__name__}",
                                  field="scene", value=type(b).__name__)
        if b.id in seen:
            raise DuplicateBlockIdError(f"block id {b.id} occurs twice in the scene", field="id", value=b.id)
        seen.add(b.id)
    return blocks


def block_by_id(scene: Sequence[SceneBlock], block_id: int) -> SceneBlock:
    """The block with ``block_id``; raises :class:`BlockNotInSceneError`."""
    for b in scene:
        if b.id == block_id:
            return b
    raise BlockNotInSceneError(f"no block with id {block_id!r} in the scene (ids: {[b.id for b in scene]})",
                               field="block_id", value=block_id)

"""Output of the grounding stage: which pixels hold the target and the base block."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data._check import finite_float, frozen_array
from cell.core.errors import ValidationError

ROLES = ("target", "base")


@dataclass(frozen=True)
class GroundedPhrase:
    """One grounded reference.

    ``box_xyxy``: (x1, y1, x2, y2) in pixels, x1 < x2 and y1 < y2. ``score`` in [0, 1].
    ``phrase``: the words of the instruction it came from; ``span``: their [start, end)
    character offsets into the instruction, when known. ``block_type``: the block type (one of
    :data:`cell.core.blocks.vocabulary.BLOCK_TYPES`) the grounder read the reference as naming,
    from the whole instruction ("the hole of the orange box" names a block with a hole though the
    phrase's noun is "box"), or None when it read none; a pose stage takes it over the phrase's
    own words.
    """

    box_xyxy: np.ndarray
    score: float
    phrase: str = ""
    span: tuple[int, int] | None = None
    block_type: str | None = None

    def __post_init__(self) -> None:
        box = frozen_array(self.box_xyxy, "box_xyxy", shape=(4,))
        if not (box[0] < box[2] and box[1] < box[3]):
            raise ValidationError(f"box must satisfy x1 < x2 and y1 < y2, got {box.tolist()}",
                                  field="box_xyxy", value=box.tolist())
        object.__setattr__(self, "box_xyxy", box)
        object.__setattr__(self, "score", finite_float(self.score, "score", lo=0.0, hi=1.0))
        if not isinstance(self.phrase, str):
            raise ValidationError("phrase must be a string", field="phrase")
        if self.span is not None:
            s = tuple(int(v) for v in self.span)
            if len(s) != 2 or s[0] < 0 or s[1] < s[0]:
                raise ValidationError(f"span must be [start, end) with 0 ≤ start ≤ end, got {self.span}", field="span")
            object.__setattr__(self, "span", s)
        if self.block_type is not None:
            from cell.core.blocks.vocabulary import BLOCK_TYPES
            if self.block_type not in BLOCK_TYPES:
                raise ValidationError(f"unknown block type {self.block_type!r}; known: {', '.join(BLOCK_TYPES)}",
                                      field="block_type", value=self.block_type)


@dataclass(frozen=True)
class GroundingResult:
    """Target and base references found in an image of ``image_size`` = (width, height).

    ``action`` is the assembly action the plugin parsed from the instruction (one of
    :data:`cell.core.data.ACTIONS`), or None when it does not parse actions.
    """

    target: GroundedPhrase
    base: GroundedPhrase
    image_size: tuple[int, int]
    instruction: str = ""
    action: str | None = None

    def __post_init__(self) -> None:
        w, h = (int(v) for v in self.image_size)
        object.__setattr__(self, "image_size", (w, h))
        for role in ROLES:
            g = getattr(self, role)
            if not isinstance(g, GroundedPhrase):
                raise ValidationError(f"{role} must be a GroundedPhrase", field=role)
            x1, y1, x2, y2 = g.box_xyxy
            if x1 < 0 or y1 < 0 or x2 > w or y2 > h:
                raise ValidationError(
                    f"{role} box {g.box_xyxy.tolist()} lies outside the {w}×{h} image", field=role)
            if g.span is not None and g.span[1] > len(self.instruction):
                raise ValidationError(f"{role} span {g.span} exceeds the instruction length", field=role)
        if self.action is not None:
            from cell.core.data.actions import ACTIONS
            if self.action not in ACTIONS:
                raise ValidationError(f"unknown action {self.action!r}; known: {', '.join(ACTIONS)}", field="action")


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two xyxy boxes (pixels)."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0

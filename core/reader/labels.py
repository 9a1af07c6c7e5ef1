"""What the reader predicts, as class indices, and the training labels of one example."""

from __future__ import annotations

import numpy as np

from cell.core.blocks.vocabulary import BLOCK_TYPES, COLORS
from cell.core.data.actions import ACTIONS
from cell.core.language.operator import TAGS, OperatorExample, RefReading

ACTION_CLASSES: tuple[str, ...] = (*ACTIONS, "none")
"""The seven actions, then ``none`` (no assembly request)."""
COLOR_CLASSES: tuple[str, ...] = (*COLORS, "none")
TYPE_CLASSES: tuple[str, ...] = (*BLOCK_TYPES, "none")
RELATION_CLASSES: tuple[str, ...] = ("left", "right", "front", "behind", "none")
PLACE_CLASSES: tuple[str, ...] = ("left", "right", "top", "bottom", "top left", "top right", "bottom left",
                                  "bottom right", "middle", "none")
"""Where in the picture a reference says its block is (``cell.core.language.lexicon.PLACES``)."""
IGNORE = -100
"""Label of a token or attribute that carries no loss."""

ROLE_TAGS: dict[str, tuple[int, int]] = {"target": (TAGS.index("T"), TAGS.index("TA")),
                                         "base": (TAGS.index("B"), TAGS.index("BA"))}
"""Per role: (reference tag, anchor tag)."""


def _index(classes: tuple[str, ...], value: str | None) -> int:
    return classes.index("none" if value is None else value)


def token_tags(offsets: np.ndarray, example: OperatorExample) -> np.ndarray:
    """L int64 tags (:data:`~cell.core.language.operator.TAGS`) of the tokens whose character
    ``offsets`` (L×2) are given; special tokens get :data:`IGNORE`."""
    tags = np.zeros(len(offsets), np.int64)
    special = offsets[:, 1] <= offsets[:, 0]
    r = example.reading
    for role, ref in (("target", r.target), ("base", r.base)):
        if ref is None:
            continue
        tag, anchor_tag = ROLE_TAGS[role]
        s, e = ref.span
        inside = (offsets[:, 0] < e) & (offsets[:, 1] > s) & ~special
        tags[inside] = tag
        if ref.anchor_span is not None:
            a0, a1 = ref.anchor_span
            tags[(offsets[:, 0] < a1) & (offsets[:, 1] > a0) & ~special] = anchor_tag
    tags[special] = IGNORE
    return tags


def attribute_labels(ref: RefReading | None) -> np.ndarray:
    """(colour, type, relation, anchor colour, anchor type, place) class indices of a
    reference; all :data:`IGNORE` without one; the anchor's without a relation."""
    if ref is None:
        return np.full(6, IGNORE, np.int64)
    has_anchor = ref.relation is not None
    return np.array([_index(COLOR_CLASSES, ref.color), _index(TYPE_CLASSES, ref.type),
                     _index(RELATION_CLASSES, ref.relation),
                     _index(COLOR_CLASSES, ref.anchor_color) if has_anchor else IGNORE,
                     _index(TYPE_CLASSES, ref.anchor_type) if has_anchor else IGNORE,
                     _index(PLACE_CLASSES, ref.place)], np.int64)

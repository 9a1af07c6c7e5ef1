"""Where in the picture a reference says its block is: a tie-break between blocks that fit it.

"The red cube on the left" with two red cubes in view: colour and type fit both, and the
grounder would refuse the reference as ambiguous. The instruction reader reads the place the
words give (:data:`cell.core.reader.labels.PLACE_CLASSES`); among the blocks that fit the phrase
equally, the one farthest that way in the image is chosen, when it is so by at least
:data:`PLACE_MARGIN` of the image over the next. Otherwise the reference stays ambiguous.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

PLACE_MARGIN: float = 0.08
"""Normalised image units (0..1) by which the chosen block must lie farther the named way."""


def place_score(box_xyxy: np.ndarray, place: str) -> float:
    """How far the way ``place`` names a normalised xyxy box's centre lies (larger: more so)."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    cx, cy = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    scores = {"left": -cx, "right": cx, "top": -cy, "bottom": cy,
              "top left": -(cx + cy) / math.sqrt(2), "top right": (cx - cy) / math.sqrt(2),
              "bottom left": (cy - cx) / math.sqrt(2), "bottom right": (cx + cy) / math.sqrt(2),
              "middle": -math.hypot(cx - 0.5, cy - 0.5)}
    if place not in scores:
        raise ValueError(f"unknown place {place!r}; known: {', '.join(scores)}")
    return scores[place]


def pick_by_place(boxes: Sequence[np.ndarray], place: str, margin: float = PLACE_MARGIN) -> int | None:
    """Index of the box lying farthest the way ``place`` names, when it does so by ``margin``
    over every other; None when none stands out (or fewer than two boxes)."""
    if len(boxes) < 2:
        return None
    s = np.array([place_score(b, place) for b in boxes])
    order = np.argsort(-s)
    return int(order[0]) if s[order[0]] - s[order[1]] >= margin else None

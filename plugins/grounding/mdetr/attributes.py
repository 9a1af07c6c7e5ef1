"""Colour verification of grounded boxes (a deviation from MDETR, docs/mdetr.md).

The tiny MDETR trained here finds the blocks well but often gives a role's best score to the
*other* phrase's block. Where the role's phrase names a colour ("the violet piece left of the
cube"), the candidates are re-ranked: the best-scoring one whose box shows enough pixels of that
colour wins. Pixels are named by the learned colour classifier
(:mod:`cell.plugins.grounding.mdetr.colours`: trained on rendered images of both sensor models,
it reads a pixel relative to its image, so exposure and white balance are part of what it
learned). With depth the colour is read on the candidate's own block pixels
(:func:`pixel_color_fraction`) rather than its box. A phrase without a colour, or one the rule
parser cannot read, is not verified.
"""

from __future__ import annotations

from typing import Any, Protocol, Sequence

import numpy as np


MIN_FRACTION = 0.12
"""Fraction of a box's central pixels that must show the colour."""


def color_fraction(rgb: np.ndarray, box_xyxy: np.ndarray, color: str, shrink: float = 0.15) -> float:
    """Fraction of the pixels in ``box_xyxy`` (px; shrunk by ``shrink`` of its size each side)
    of ``rgb`` (H×W×3 uint8) the colour classifier names ``color``."""
    from cell.plugins.grounding.mdetr.colours import default_classifier, image_reference

    H, W = rgb.shape[:2]
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    dx, dy = shrink * (x2 - x1), shrink * (y2 - y1)
    X1, Y1 = int(np.clip(np.floor(x1 + dx), 0, W - 1)), int(np.clip(np.floor(y1 + dy), 0, H - 1))
    X2, Y2 = int(np.clip(np.ceil(x2 - dx), X1 + 1, W)), int(np.clip(np.ceil(y2 - dy), Y1 + 1, H))
    patch = np.ascontiguousarray(rgb[Y1:Y2, X1:X2]).reshape(-1, 3)
    return default_classifier().fraction(patch, image_reference(rgb), color)


def pixel_color_fraction(rgb: np.ndarray, rows: np.ndarray, cols: np.ndarray, color: str) -> float:
    """Fraction of the pixels (``rows``, ``cols``: px of ``rgb``) the colour classifier names
    ``color``: the colour of a block read on its own pixels (e.g. those depth shows standing out
    of the table) instead of its box, whose corners show the table around a slanted block."""
    from cell.plugins.grounding.mdetr.colours import default_classifier, image_reference

    H, W = rgb.shape[:2]
    rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
    ok = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
    if not ok.any():
        return 0.0
    return default_classifier().fraction(rgb[rows[ok], cols[ok]], image_reference(rgb), color)


def phrase_color(phrase: str) -> str | None:
    """The colour the head of a referring expression names, or None."""
    from cell.core.language.parsing import parse_expression
    if not phrase:
        return None
    try:
        return parse_expression(phrase).color
    except Exception:  # noqa: BLE001 - free text the rule parser does not know
        return None


def phrase_is_read(phrase: str) -> bool:
    """Whether the rule reader reads the whole phrase (its colour, type and relation are all it
    says)."""
    from cell.core.language.parsing import parse_expression
    if not phrase:
        return False
    try:
        parse_expression(phrase)
    except Exception:  # noqa: BLE001 - free text the rule parser does not know
        return False
    return True


def phrase_type(phrase: str) -> str | None:
    """The block type the head of a referring expression names, or None (generic noun, free text)."""
    from cell.core.blocks.identify import type_from_phrase
    return type_from_phrase(phrase)


RELATION_MARGIN = 0.0075
"""m: how far a candidate must lie on the named side of the anchor (the datagen uses a relation
only when the referent is ≥ 15 mm on that side and no other block matching the head is on it at
all; visible-surface centres are measured, not block centres)."""


def phrase_relation(phrase: str) -> tuple[str, str | None, str | None] | None:
    """(relation kind, anchor type, anchor colour) of a referring expression with a spatial
    relation ("the cube left of the red bar" → ("left", "bar", "red")), else None."""
    from cell.core.language.parsing import parse_expression
    if not phrase:
        return None
    try:
        rel = parse_expression(phrase).relation
    except Exception:  # noqa: BLE001 - free text the rule parser does not know
        return None
    if rel is None:
        return None
    return rel.kind, rel.anchor.type, rel.anchor.color


def relation_holds(kind: str, p: np.ndarray, anchor: np.ndarray, margin: float = RELATION_MARGIN) -> bool:
    """Whether camera-frame point ``p`` (m) is ``kind`` (left/right/front/behind) of ``anchor``:
    camera x for left/right, depth z for front/behind (as :mod:`cell.core.language.referring`)."""
    from cell.core.language.referring import RELATIONS
    if kind not in RELATIONS:
        return False
    d = {"left": anchor[0] - p[0], "right": p[0] - anchor[0], "front": anchor[2] - p[2], "behind": p[2] - anchor[2]}
    return bool(d[kind] > margin)


def uniquely_denoting_anchors(kind: str, anchors: list, referents: list, iou_fn) -> set[int]:
    """Queries of the ``anchors`` ((candidate, camera-frame point m)) under which exactly one
    block of ``referents`` ((candidate, point), best first; candidates overlapping by IoU > 0.5
    count as one block) lies on the ``kind`` side: a referring expression names its referent
    uniquely, so an anchor that leaves two blocks of the referent's description on that side is
    not the one the speaker meant."""
    out = set()
    for a, pa in anchors:
        seen: list = []
        for x, px in referents:
            if x.query == a.query or iou_fn(a.box_xyxy, x.box_xyxy) > 0.5 or not relation_holds(kind, px, pa):
                continue
            if all(iou_fn(x.box_xyxy, y.box_xyxy) <= 0.5 for y in seen):
                seen.append(x)
        if len(seen) == 1:
            out.add(a.query)
    return out


class BlockMeasure(Protocol):
    """What depth tells about a candidate's block (the grounder's
    :class:`~cell.plugins.grounding.mdetr.grounder.DepthMeasure` is one); every method takes a
    :class:`~cell.plugins.grounding.mdetr.roles.RoleCandidate`."""

    def fits(self, c: Any, type_name: str) -> bool | None:
        """Whether the block can be a ``type_name`` (None: undecidable; False: no block)."""

    def locate(self, c: Any) -> np.ndarray | None:
        """The block's camera-frame centre (m), or None."""

    def is_block(self, c: Any) -> bool:
        """Whether a block stands out of the table in the candidate's box."""

    def pixels(self, c: Any) -> tuple[np.ndarray, np.ndarray] | None:
        """(rows, cols) px of the block's pixels, or None."""

    def single_block(self, c: Any) -> bool:
        """Whether the block's pixels measure as one block (not piled or touching ones)."""


def verify_colors(decisions: dict, rgb: np.ndarray, instruction: str, iou_fn, min_fraction: float = MIN_FRACTION,
                  min_score: float = 0.02, top_k: int = 8, measure: BlockMeasure | None = None,
                  extra: Sequence[Any] = ()) -> dict:
    """Re-decide target and base of one image (``roles.RoleDecision``; boxes normalised xyxy)
    jointly, with the colours their phrases name as constraints.

    A candidate *satisfies* its role when the role's phrase names no colour, or when its box
    shows ``min_fraction`` of that colour and it scores at least ``min_score``. Over the pairs of
    distinct blocks (``iou_fn(a, b)`` ≤ 0.5) from each role's ``top_k`` pool, the pair with the
    most satisfied roles wins, then the highest product of role scores: a network that gives the
    base's block to the target (a common error of the tiny model) is corrected by the base's
    colour. The alternatives a role keeps for the ambiguity rule are its other candidates that
    satisfy it, never the other role's block. ``color_fit`` records the verdict: True (the
    chosen box satisfies the colour), False (no candidate but the other role's block shows it:
    the grounder refuses it as not in view), None (not verified: no colour named, or only boxes
    scoring below ``min_score`` show it). The score a candidate needs is its
    *mention* score (its target plus base role score: the mass on either phrase's tokens), so a
    block the network links to the wrong phrase can still take the role its colour names.

    ``measure`` (:class:`BlockMeasure`, from the observation's depth; None: RGB only) adds what
    depth shows:

    - *type*: a candidate satisfies its role only when its block can be of the type its phrase
      names (:meth:`BlockMeasure.fits`; undecidable counts as fitting). The type ranks and
      filters rivals (``color_fit`` stays the colour's verdict; ``type_fit`` records the type's
      for the chosen candidate). A measured type needs no network score: the depth pixels show a
      block of that size. ``type_in_view`` is False when depth measured every block among the
      role's candidates and none fits the named type: the grounder then refuses the reference.
    - *relation*: a phrase with a spatial relation ("the drum behind the tab") is checked the way
      the expression is defined (:func:`cell.core.language.referring.resolve`): a candidate
      satisfies it when some other candidate matching the anchor's colour and type lies on the
      named side of it (:func:`relation_holds`); undecidable (no located anchor) counts as
      holding. An anchor whose size fits the anchor's type outranks those whose fit is
      undecidable; of several possible anchors only those under which exactly one candidate of
      the referent's description lies on the named side are kept
      (:func:`uniquely_denoting_anchors`); a referent whose pixels do not measure as one block
      leaves its relation undecided (its pixels' centre lies between it and a touching
      neighbour). ``relation_fit`` records the verdict for the chosen candidate.
    - *block*: a candidate in whose box no block stands out of the table satisfies no role; one
      in which a block stands needs no mention score to take the colour its box shows.
    - *colour on the block*: a colour is read on the block's own pixels
      (:func:`pixel_color_fraction`) rather than on its box.
    - *blocks the network missed*: ``extra`` candidates (score 0, e.g. the boxes of
      :func:`cell.core.depth.proposals.block_proposals`) join every role's pool and the anchors
      of a relation whose anchor names a colour or type. Having no network score, such a
      candidate satisfies a role only when its phrase names a colour or a type for it to show.

    ``color_fit`` is False too when the chosen box does not show the named colour and every
    candidate that does is ruled out by what depth measures (a type it cannot be, a relation it
    breaks, no block in its box): no block in view is what the phrase says.

    The rule's parts are the named checks of :mod:`cell.plugins.grounding.mdetr.joint`.
    """
    from cell.plugins.grounding.mdetr.joint import decide_jointly  # its parts, as named checks

    return decide_jointly(decisions, rgb, instruction, iou_fn, min_fraction=min_fraction, min_score=min_score,
                          top_k=top_k, measure=measure, extra=extra)

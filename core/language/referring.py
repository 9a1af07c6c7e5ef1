"""CLEVR-Ref+-style referring expressions: structures, their evaluation on a scene, and sampling.

A :class:`RefExp` is the *meaning* of a phrase such as "the red cube left of the blue bar": an
optional type, an optional colour and an optional one-hop spatial :class:`Relation` to another,
attribute-only, expression (the anchor). :func:`resolve` evaluates it on a scene, the way
CLEVR-Ref+ executes its program: the anchor must denote exactly one block, then the relation
filters the blocks that match the head's attributes.

Relations are read from the camera (OpenCV frame, metres): "left of"/"right of" compare camera
x, "in front of"/"behind" compare depth z (closer to the camera is in front). A relation holds
when the signed difference exceeds ``margin``. The generator uses a relation only when the
referent satisfies it by :data:`RELATION_MARGIN_M` *and* no other block matching the head lies
on that side of the anchor at all (margin 0), so no borderline relation is ever needed to tell
blocks apart.

:func:`referring_expressions` lists every expression that denotes one block uniquely;
:func:`describe` samples one, preferring the simplest, and renders it as text.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Collection, Sequence

import numpy as np

from cell.core.blocks.vocabulary import COLOR_SYNONYMS, TYPE_NOUNS, check_color, check_type
from cell.core.errors import ValidationError
from cell.core.language.errors import NoUniqueReferenceError
from cell.core.language.scene import SceneBlock, block_by_id, check_scene

RELATION_MARGIN_M: float = 0.015
"""Minimum camera-frame offset (metres) for a spatial relation to be used by the generator."""

RELATIONS: tuple[str, ...] = ("left", "right", "front", "behind")

RELATION_WORDS: dict[str, str] = {
    "left": "left of",
    "right": "right of",
    "front": "in front of",
    "behind": "behind",
}
"""Surface words of each relation (referent ``<word>`` anchor)."""

GENERIC_NOUNS: tuple[str, ...] = ("block", "object", "piece")
"""Nouns that fit any block type."""

PREFERENCE: float = 0.35
"""Sampling weight ratio between one complexity tier and the next simpler one."""


@dataclass(frozen=True)
class Relation:
    """``kind`` ∈ :data:`RELATIONS` relative to ``anchor`` (an expression without relation)."""

    kind: str
    anchor: "RefExp"

    def __post_init__(self) -> None:
        if self.kind not in RELATIONS:
            raise ValidationError(f"unknown relation {self.kind!r}; known: {', '.join(RELATIONS)}",
                                  field="relation", value=self.kind)
        if not isinstance(self.anchor, RefExp):
            raise ValidationError("relation anchor must be a RefExp", field="anchor")
        if self.anchor.relation is not None:
            raise ValidationError("relation anchors must not have a relation themselves (one hop only)",
                                  field="anchor")


@dataclass(frozen=True)
class RefExp:
    """The meaning of a definite description: ``type`` and ``color`` are vocabulary names or None
    (None matches anything), ``relation`` an optional spatial filter."""

    type: str | None = None
    color: str | None = None
    relation: Relation | None = None

    def __post_init__(self) -> None:
        if self.type is not None:
            check_type(self.type)
        if self.color is not None:
            check_color(self.color)


def complexity(expr: RefExp) -> int:
    """Tier of an expression: 0 no attribute, 1 one attribute, 2 type and colour, 3 relational."""
    if expr.relation is not None:
        return 3
    return int(expr.type is not None) + int(expr.color is not None)


def _matches(block: SceneBlock, type_: str | None, color: str | None) -> bool:
    return (type_ is None or block.type == type_) and (color is None or block.color == color)


def relation_offset(kind: str, block: SceneBlock, anchor: SceneBlock) -> float:
    """Signed camera-frame offset (metres) by which ``block`` is ``kind`` of ``anchor``; > 0 means yes."""
    (bx, _, bz), (ax, _, az) = block.position_cam, anchor.position_cam
    if kind == "left":
        return ax - bx
    if kind == "right":
        return bx - ax
    if kind == "front":
        return az - bz
    if kind == "behind":
        return bz - az
    raise ValidationError(f"unknown relation {kind!r}", field="relation", value=kind)


def resolve(expr: RefExp, scene: Sequence[SceneBlock], *, margin: float = RELATION_MARGIN_M) -> list[int]:
    """Ids (in scene order) of the blocks ``expr`` denotes.

    A relation holds when :func:`relation_offset` exceeds ``margin`` (metres). If the anchor
    does not denote exactly one block the description fails and the result is empty.
    """
    blocks = check_scene(scene)
    found = [b for b in blocks if _matches(b, expr.type, expr.color)]
    if expr.relation is not None:
        anchors = resolve(expr.relation.anchor, blocks, margin=margin)
        if len(anchors) != 1:
            return []
        anchor = block_by_id(blocks, anchors[0])
        found = [b for b in found
                 if b.id != anchor.id and relation_offset(expr.relation.kind, b, anchor) > margin]
    return [b.id for b in found]


def denotes_uniquely(expr: RefExp, scene: Sequence[SceneBlock], block_id: int) -> bool:
    """True when ``expr`` denotes exactly ``block_id`` both with the relation margin
    :data:`RELATION_MARGIN_M` and with margin 0 (so no borderline distractor exists)."""
    return (resolve(expr, scene) == [block_id]
            and resolve(expr, scene, margin=0.0) == [block_id])


def _attribute_heads(block: SceneBlock) -> tuple[tuple[str | None, str | None], ...]:
    return ((None, None), (block.type, None), (None, block.color), (block.type, block.color))


def _unique_attribute_expressions(blocks: tuple[SceneBlock, ...], block: SceneBlock) -> list[RefExp]:
    out = []
    for t, c in _attribute_heads(block):
        if sum(_matches(b, t, c) for b in blocks) == 1:
            out.append(RefExp(t, c))
    return out


def referring_expressions(scene: Sequence[SceneBlock], block_id: int,
                          anchors: Collection[int] | None = None) -> list[RefExp]:
    """Every expression the generator may use for ``block_id``, simplest tier first.

    Attribute-only expressions must match only this block. Relational ones (one hop, anchor
    described by a unique attribute-only expression) must satisfy :func:`denotes_uniquely` and
    be non-degenerate: their head alone must *not* already be unique (CLEVR-Ref+'s redundancy
    rejection). ``anchors``: the ids of the blocks a relation may name as its anchor (None: any
    block), e.g. the blocks a picture shows recognisably; uniqueness is still over the whole
    ``scene``. Raises :class:`~cell.core.language.errors.BlockNotInSceneError`.
    """
    blocks = check_scene(scene)
    target = block_by_id(blocks, block_id)
    exprs = _unique_attribute_expressions(blocks, target)
    anchor_exprs = {b.id: _unique_attribute_expressions(blocks, b) for b in blocks if b.id != block_id}
    for t, c in _attribute_heads(target):
        head = [b for b in blocks if _matches(b, t, c)]
        if len(head) == 1:
            continue  # degenerate: the relation would narrow nothing
        for kind in RELATIONS:
            for anchor in blocks:
                if anchor.id == block_id or not anchor_exprs[anchor.id]:
                    continue
                if anchors is not None and anchor.id not in anchors:
                    continue
                if relation_offset(kind, target, anchor) <= RELATION_MARGIN_M:
                    continue
                if any(b.id not in (block_id, anchor.id) and relation_offset(kind, b, anchor) > 0.0
                       for b in head):
                    continue
                exprs.extend(RefExp(t, c, Relation(kind, a)) for a in anchor_exprs[anchor.id])
    return sorted(exprs, key=complexity)  # stable: keeps the deterministic enumeration order


def _pick(items: Sequence, rng: np.random.Generator):
    return items[int(rng.integers(len(items)))]


def choose_expression(scene: Sequence[SceneBlock], block_id: int, rng: np.random.Generator,
                      anchors: Collection[int] | None = None) -> RefExp:
    """Sample a unique expression for ``block_id`` (relation anchors among ``anchors``, see
    :func:`referring_expressions`).

    The complexity tier is drawn with weight ``PREFERENCE**k`` for the k-th tier above the
    simplest one available. In the relational tier a (head, relation, anchor block) triple is
    drawn uniformly, then the anchor's simplest description. Raises
    :class:`~cell.core.language.errors.NoUniqueReferenceError` when no expression exists.
    """
    blocks = check_scene(scene)
    exprs = referring_expressions(blocks, block_id, anchors)
    if not exprs:
        raise NoUniqueReferenceError(
            f"no referring expression denotes block {block_id} uniquely (identical blocks with no "
            f"usable relation, margin {RELATION_MARGIN_M * 1000:.0f} mm)", block_id=block_id)
    tiers = sorted({complexity(e) for e in exprs})
    weights = np.array([PREFERENCE ** (t - tiers[0]) for t in tiers])
    tier = tiers[int(rng.choice(len(tiers), p=weights / weights.sum()))]
    in_tier = [e for e in exprs if complexity(e) == tier]
    if tier != 3:
        return _pick(in_tier, rng)
    groups: dict[tuple, list[RefExp]] = {}
    for e in in_tier:
        assert e.relation is not None
        key = (e.type, e.color, e.relation.kind, resolve(e.relation.anchor, blocks)[0])
        groups.setdefault(key, []).append(e)
    group = _pick(list(groups.values()), rng)
    simplest = min(complexity(e.relation.anchor) for e in group)  # type: ignore[union-attr]
    return _pick([e for e in group if complexity(e.relation.anchor) == simplest], rng)  # type: ignore[union-attr]


def render(expr: RefExp, rng: np.random.Generator, *, held_out: bool = False) -> str:
    """Text of ``expr`` starting with "the", with nouns and colours drawn from the synonyms.

    With ``held_out=True`` half of the coloured or relational phrases use a relative clause
    ("the cube that is red", "the red cube that is left of the bar"), a form absent from
    training. Anchors are always rendered in the prenominal training form.
    """
    noun = _pick(TYPE_NOUNS[expr.type], rng) if expr.type is not None else _pick(GENERIC_NOUNS, rng)
    color = _pick(COLOR_SYNONYMS[expr.color], rng) if expr.color is not None else None
    relative = held_out and (color is not None or expr.relation is not None) and rng.random() < 0.5
    rel_text = ""
    if expr.relation is not None:
        anchor = render(expr.relation.anchor, rng)
        rel_text = f"{RELATION_WORDS[expr.relation.kind]} {anchor}"
    if relative and expr.relation is None:
        return f"the {noun} that is {color}"
    head = f"the {color} {noun}" if color is not None else f"the {noun}"
    if expr.relation is None:
        return head
    return f"{head} that is {rel_text}" if relative else f"{head} {rel_text}"


def describe(scene: Sequence[SceneBlock], block_id: int, rng: np.random.Generator,
             *, held_out: bool = False, anchors: Collection[int] | None = None) -> tuple[RefExp, str]:
    """Sample a unique expression for ``block_id`` (:func:`choose_expression`, relation anchors
    among ``anchors``) and render it."""
    expr = choose_expression(scene, block_id, rng, anchors)
    return expr, render(expr, rng, held_out=held_out)

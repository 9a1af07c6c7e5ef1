"""The joint decision of target and base, as small named checks.

:func:`cell.plugins.grounding.mdetr.attributes.verify_colors` documents the rule; this module
is its parts, each testable alone:

- :func:`role_evidence`: what a role's phrase names (colour, type, relation) and, per candidate
  of its pool, whether the box shows the colour and whether depth allows the type;
- :func:`relation_verdicts`: per candidate, whether the phrase's spatial relation holds (None:
  undecidable);
- :class:`Checks`: the per-candidate tests the decision is made of (``enough`` evidence,
  ``color_ok``, ``allowed``, ``satisfies``, ``as_sure``, ``apart``);
- :func:`best_pair`: the pair of distinct blocks that satisfies most roles, then scores best;
- :func:`decide_role`: a role's decision for the chosen pair (its verdicts and the rivals the
  ambiguity rule compares it with).

Boxes are normalised xyxy; camera-frame points are metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable, Sequence

import numpy as np

from cell.plugins.grounding.mdetr.attributes import (
    BlockMeasure,
    color_fraction,
    phrase_color,
    phrase_relation,
    phrase_type,
    pixel_color_fraction,
    relation_holds,
    uniquely_denoting_anchors,
)

ROLES: tuple[str, str] = ("target", "base")

Fraction = Callable[[Any, str], float]
"""``fraction(candidate, colour)``: the share of the candidate's pixels the classifier names ``colour``."""


@dataclass
class RoleEvidence:
    """One role's phrase and its candidate pool: the ``color``, ``type`` and ``relation`` the
    phrase names (None: not named, or no depth to check the type or relation with), and per
    candidate (keyed by ``id``) whether its pixels ``shows`` the colour (True when none is
    named), whether depth lets it be of the type (``typed``: None undecidable or not named) and
    whether the relation holds (``related``, filled by :func:`relation_verdicts`)."""

    pool: list
    color: str | None
    type: str | None
    relation: tuple[str, str | None, str | None] | None
    shows: dict[int, bool]
    typed: dict[int, bool | None]
    related: dict[int, bool | None] = field(default_factory=dict)


def color_reader(rgb: np.ndarray, measure: BlockMeasure | None) -> Fraction:
    """A candidate's colour fraction: on the block's own pixels where depth gives them, else on
    its box (normalised xyxy, scaled to ``rgb``)."""
    H, W = rgb.shape[:2]
    scale = np.array([W, H, W, H], float)

    def fraction(x: Any, color: str) -> float:
        px = measure.pixels(x) if measure is not None else None
        if px is not None:
            return pixel_color_fraction(rgb, px[0], px[1], color)
        return color_fraction(rgb, x.box_xyxy * scale, color)

    return fraction


def role_evidence(decision: Any, instruction: str, extra: Sequence[Any], fraction: Fraction, *,
                  min_fraction: float, top_k: int, measure: BlockMeasure | None) -> RoleEvidence:
    """The :class:`RoleEvidence` of one role (``decision``: its ``roles.RoleDecision``): the
    pool is its ``top_k`` candidates and the ``extra`` ones."""
    pool = list(decision.candidates())[:top_k] + list(extra)
    phrase = instruction[decision.span[0]:decision.span[1]] if decision.span else ""
    color = phrase_color(phrase)
    shows = {id(x): color is None or fraction(x, color) >= min_fraction for x in pool}
    type_name = phrase_type(phrase) if measure is not None else None
    typed = {id(x): None if type_name is None or measure is None else measure.fits(x, type_name) for x in pool}
    relation = phrase_relation(phrase) if measure is not None else None
    return RoleEvidence(pool, color, type_name, relation, shows, typed)


def relation_verdicts(ev: RoleEvidence, everyone: Sequence[Any], extra: Sequence[Any], fraction: Fraction,
                      measure: BlockMeasure, iou_fn: Callable, *, min_fraction: float) -> dict[int, bool | None]:
    """Per candidate of ``ev.pool`` (by ``id``), whether the phrase's relation holds: some other
    candidate matching the anchor's colour and type (``everyone``: both roles' network
    candidates; ``extra`` too when the anchor names a colour or type) lies on the named side.
    Anchors whose size fits the anchor's type outrank undecided ones; of several, those under
    which exactly one block of the referent's description lies on that side are kept. None
    (undecided) without a located anchor, or for a referent whose pixels are not one block;
    False when the only anchor in view is the referent itself."""
    if ev.relation is None:
        return {}
    kind, a_type, a_color = ev.relation
    fits, locate = measure.fits, measure.locate
    named = list(extra) if (a_type is not None or a_color is not None) else []
    anchors = [a for a in [*everyone, *named]
               if (a_color is None or fraction(a, a_color) >= min_fraction)
               and (a_type is None or fits(a, a_type) is not False)]
    located = [(a, p) for a, p in ((a, locate(a)) for a in anchors) if p is not None]
    anchor_queries = {a.query for a, _ in located}
    sure = {a.query for a, _ in located if a_type is not None and fits(a, a_type) is True}
    where = {x.query: (locate(x) if measure.single_block(x) else None) for x in ev.pool}
    usable = [(a, p) for a, p in located if not sure or a.query in sure]
    matching = [x for x in ev.pool if where[x.query] is not None and ev.shows[id(x)]
                and ev.typed[id(x)] is not False and measure.is_block(x)]
    keep = uniquely_denoting_anchors(kind, usable, [(x, where[x.query]) for x in matching], iou_fn)
    if keep and len(keep) < len(usable):
        sure = keep
    out: dict[int, bool | None] = {}
    for x in ev.pool:
        px = where[x.query]
        others = [p for a, p in located if a.query != x.query and iou_fn(a.box_xyxy, x.box_xyxy) <= 0.5
                  and (not sure or a.query in sure)]
        if not others:  # the only anchor in view is the referent is impossible; none at all: undecided
            out[id(x)] = False if x.query in anchor_queries else None
        else:
            out[id(x)] = None if px is None else any(relation_holds(kind, px, p) for p in others)
    return out


class Checks:
    """The per-candidate tests of the joint decision over both roles' :class:`RoleEvidence`.
    ``decisions``: the network's role decisions (their candidates' scores are the evidence);
    ``extra``: candidates with no network score (blocks the network missed); ``is_block``: depth's
    verdict that a block stands in a candidate's box (None: RGB only)."""

    def __init__(self, roles: dict[str, RoleEvidence], decisions: dict, extra: Sequence[Any], *,
                 min_score: float, iou_fn: Callable, is_block: Callable[[Any], bool] | None) -> None:
        self.roles = roles
        self.min_score = min_score
        self.iou_fn = iou_fn
        self.is_block = is_block
        self.extra_ids = {id(x) for x in extra}
        self.role_score = {r: {x.query: x.score for x in decisions[r].candidates()} for r in ROLES}

    def evidence(self, x: Any) -> float:
        """The candidate's mention score: its target plus base role score."""
        return self.role_score["target"].get(x.query, 0.0) + self.role_score["base"].get(x.query, 0.0)

    def enough(self, x: Any) -> bool:
        """Whether the network mentions the candidate enough, or depth shows a block in its box."""
        return self.evidence(x) >= self.min_score or (self.is_block is not None and bool(self.is_block(x)))

    def color_ok(self, role: str, x: Any) -> bool:
        """Whether the candidate shows the role's colour (with enough evidence where one is named)."""
        ev = self.roles[role]
        return ev.shows[id(x)] and (ev.color is None or self.enough(x))

    def allowed(self, role: str, x: Any) -> bool:
        """Neither depth nor the phrase rules ``x`` out, its colour aside: a type it cannot be, a
        relation it breaks, no block in its box, or (for a candidate without a network score) a
        phrase that names neither colour nor type for it to show."""
        ev = self.roles[role]
        if ev.typed[id(x)] is False or ev.related.get(id(x)) is False:
            return False
        if self.is_block is not None and not self.is_block(x):
            return False
        return id(x) not in self.extra_ids or ev.color is not None or ev.type is not None

    def satisfies(self, role: str, x: Any) -> bool:
        """Whether the candidate satisfies the role: allowed and showing its colour."""
        return self.allowed(role, x) and self.color_ok(role, x)

    def as_sure(self, role: str, x: Any, chosen: Any) -> bool:
        """Whether depth is as sure of ``x`` as of ``chosen``: a measured type fit or a holding
        relation of the chosen candidate that ``x`` lacks makes ``x`` no rival."""
        ev = self.roles[role]
        if ev.typed[id(chosen)] is True and ev.typed[id(x)] is not True:
            return False
        return not (ev.related.get(id(chosen)) is True and ev.related.get(id(x)) is not True)

    def sure(self, role: str, x: Any) -> bool:
        """Whether depth confirms the type the role's phrase names for ``x`` (its size measured to
        fit). A block the image border cuts, or one depth cannot measure, is allowed but not
        confirmed, and where both roles are satisfied either way yields to one that is ("the flat
        white bar" is the whole bar in view, not a white block cut by the border)."""
        ev = self.roles[role]
        return ev.type is not None and ev.typed.get(id(x)) is True

    def apart(self, a: Any, b: Any) -> bool:
        """Whether two candidates are distinct blocks (other queries, box IoU ≤ 0.5)."""
        return a.query != b.query and self.iou_fn(a.box_xyxy, b.box_xyxy) <= 0.5


def best_pair(checks: Checks) -> tuple[Any, Any] | None:
    """The (target, base) pair of distinct blocks from the two pools with the most satisfied
    roles, then (both satisfied) the most whose type depth confirms (:meth:`Checks.sure`), then the highest
    product of role scores (the first such pair in pool order); None when no two distinct blocks
    are in the pools."""
    pair, key = None, None
    for t in checks.roles["target"].pool:
        for b in checks.roles["base"].pool:
            if not checks.apart(t, b):
                continue
            ok_t, ok_b = checks.satisfies("target", t), checks.satisfies("base", b)
            sure = checks.sure("target", t) + checks.sure("base", b) if ok_t and ok_b else 0
            k = (ok_t + ok_b, sure, t.score * b.score)
            if key is None or k > key:
                pair, key = (t, b), k
    return pair


def decide_role(role: str, chosen: Any, other: Any, decision: Any, checks: Checks) -> Any:
    """``decision`` with ``chosen`` as its box, the rivals the ambiguity rule compares it with
    (candidates apart from ``other`` that satisfy the role as surely as ``chosen``) and the
    verdicts: ``color_fit`` (True shown; False no allowed candidate shows the colour; None not
    verified), ``type_fit``, ``relation_fit`` and ``type_in_view`` (False: depth measured every
    candidate's block and none can be the named type)."""
    ev = checks.roles[role]
    rest = [x for x in ev.pool if x is not chosen and checks.apart(x, other)]
    fit = None
    if ev.color is not None:
        if checks.color_ok(role, chosen):
            fit = True
        elif not any(ev.shows[id(x)] and checks.allowed(role, x) for x in [chosen, *rest]):
            fit = False
    if checks.satisfies(role, chosen) and (ev.color is not None or ev.type is not None or ev.relation is not None):
        # other colours and types are no referents, nor rivals; nor is a block of which depth
        # cannot say what the chosen block's depth says (a measured type fit, a relation that holds)
        rest = [x for x in rest if checks.satisfies(role, x) and checks.as_sure(role, x, chosen)]
    elif fit:
        rest = [x for x in rest if checks.color_ok(role, x)]
    tfit = ev.typed.get(id(chosen)) if ev.type is not None else None
    rfit = ev.related.get(id(chosen)) if ev.relation is not None else None
    tin = None
    if ev.type is not None:
        verdicts = [ev.typed[id(x)] for x in ev.pool if checks.is_block is None or checks.is_block(x)]
        tin = False if verdicts and all(v is False for v in verdicts) else (True if any(verdicts) else None)
    return replace(decision, best=chosen, alternatives=tuple(rest), color=ev.color, color_fit=fit,
                   type_name=ev.type, type_fit=tfit, relation_fit=rfit, type_in_view=tin)


def decide_jointly(decisions: dict, rgb: np.ndarray, instruction: str, iou_fn: Callable, *, min_fraction: float,
                   min_score: float, top_k: int, measure: BlockMeasure | None, extra: Sequence[Any]) -> dict:
    """The rule of :func:`~cell.plugins.grounding.mdetr.attributes.verify_colors`, from its parts."""
    fraction = color_reader(rgb, measure)
    roles = {r: role_evidence(decisions[r], instruction, extra, fraction, min_fraction=min_fraction, top_k=top_k,
                              measure=measure) for r in ROLES}
    if measure is not None:
        everyone = list({x.query: x for r in ROLES for x in decisions[r].candidates()}.values())
        for r in ROLES:
            roles[r].related = relation_verdicts(roles[r], everyone, extra, fraction, measure, iou_fn,
                                                 min_fraction=min_fraction)
    checks = Checks(roles, decisions, extra, min_score=min_score, iou_fn=iou_fn,
                    is_block=measure.is_block if measure is not None else None)
    pair = best_pair(checks)
    out = dict(decisions)
    if pair is None:  # a single block in view: nothing to decide jointly
        return out
    out["target"] = decide_role("target", pair[0], pair[1], decisions["target"], checks)
    out["base"] = decide_role("base", pair[1], pair[0], decisions["base"], checks)
    return out

"""The joint decision's named checks (plugins/grounding/mdetr/joint.py), each alone: the role
evidence, the relation verdicts, the per-candidate checks, the best pair and a role's verdicts.
The decision as a whole is tested through ``verify_colors`` (test_mdetr_attributes.py,
test_mdetr_rivals.py)."""

from __future__ import annotations

import numpy as np

from cell.core.blocks.vocabulary import COLORS
from cell.core.data.grounding import box_iou
from cell.plugins.grounding.mdetr.joint import (
    Checks,
    RoleEvidence,
    best_pair,
    color_reader,
    decide_role,
    relation_verdicts,
    role_evidence,
)
from cell.plugins.grounding.mdetr.roles import RoleCandidate, RoleDecision
from depth_stub import DepthStub

W, H = 200, 100
RED, BLUE, WHITE = [20, 20, 60, 60], [120, 20, 160, 60], [80, 70, 110, 95]


def _image() -> np.ndarray:
    img = np.full((H, W, 3), (120, 110, 100), np.uint8)
    img[20:60, 20:60] = COLORS["red"]
    img[20:60, 120:160] = COLORS["blue"]
    img[70:95, 80:110] = COLORS["white"]
    return img


def _cand(q: int, box_px: list[float], score: float) -> RoleCandidate:
    return RoleCandidate(q, np.array(box_px, float) / np.array([W, H, W, H]), score)


def _iou(a, b) -> float:  # type: ignore[no-untyped-def]
    return box_iou(np.asarray(a), np.asarray(b))


def _ev(pool: list, *, color=None, type_name=None, relation=None, shows=None, typed=None,  # type: ignore[no-untyped-def]
        related=None) -> RoleEvidence:
    return RoleEvidence(pool, color, type_name, relation, shows or {id(x): True for x in pool},
                        typed or {id(x): None for x in pool}, related or {})


def _decisions(t: list, b: list) -> dict:
    return {"target": RoleDecision(t[0], tuple(t[1:]), (0, 1)), "base": RoleDecision(b[0], tuple(b[1:]), (0, 1))}


def test_role_evidence_reads_the_phrase_and_the_pixels() -> None:
    red, blue = _cand(0, RED, 0.6), _cand(1, BLUE, 0.5)
    text = "put the red cube on the bar"
    dec = RoleDecision(red, (blue,), (4, 16))
    fraction = color_reader(_image(), None)
    ev = role_evidence(dec, text, (), fraction, min_fraction=0.12, top_k=8, measure=None)
    assert ev.color == "red" and ev.shows == {id(red): True, id(blue): False}
    assert ev.type is None and ev.relation is None  # no depth: neither type nor relation is checked
    cube_fits = DepthStub(fits=lambda c, t: c.query == 0)
    ev = role_evidence(dec, text, (), fraction, min_fraction=0.12, top_k=1, measure=cube_fits)
    assert ev.type == "cube" and ev.pool == [red] and ev.typed == {id(red): True}


def test_a_relation_holds_only_on_the_named_side_of_a_located_anchor() -> None:
    left, right, anchor = _cand(0, RED, 0.6), _cand(1, BLUE, 0.5), _cand(2, WHITE, 0.4)
    where = {0: np.array([-0.1, 0, 0.5]), 1: np.array([0.1, 0, 0.5]), 2: np.array([0.0, 0, 0.5])}
    measure = DepthStub(locate=lambda c: where[c.query])
    ev = _ev([left, right], relation=("left", None, "white"))
    verdict = relation_verdicts(ev, [left, right, anchor], (), color_reader(_image(), None), measure, _iou,
                                min_fraction=0.12)
    assert verdict == {id(left): True, id(right): False}
    unlocated = DepthStub(locate=lambda c: None)
    verdict = relation_verdicts(ev, [left, right, anchor], (), color_reader(_image(), None), unlocated, _iou,
                                min_fraction=0.12)
    assert verdict == {id(left): None, id(right): None}  # no anchor located: undecided
    assert relation_verdicts(_ev([left]), [left], (), color_reader(_image(), None), measure, _iou,
                             min_fraction=0.12) == {}


def test_the_checks_combine_evidence_colour_depth_and_distinctness() -> None:
    red, blue, missed = _cand(0, RED, 0.6), _cand(1, BLUE, 0.01), _cand(9, WHITE, 0.0)
    roles = {"target": _ev([red, blue, missed], color="red",
                           shows={id(red): True, id(blue): True, id(missed): True},
                           typed={id(red): True, id(blue): False, id(missed): None}),
             "base": _ev([blue, red, missed])}
    dec = _decisions([red, blue], [blue, red])
    checks = Checks(roles, dec, [missed], min_score=0.02, iou_fn=_iou, is_block=None)
    assert checks.evidence(red) == 0.6 + 0.6 and checks.evidence(missed) == 0.0
    assert checks.enough(red) and not checks.enough(missed)
    assert not checks.allowed("target", blue)  # depth rules its type out
    assert checks.allowed("target", missed)  # no network score, but the phrase names a colour it can show
    assert not checks.allowed("base", missed)  # the base's phrase names nothing for it to show
    assert checks.satisfies("target", red) and not checks.satisfies("target", missed)  # no evidence
    assert not checks.as_sure("target", missed, red)  # the chosen block's type is measured, the rival's is not
    assert checks.apart(red, blue) and not checks.apart(red, red)
    blocks = Checks(roles, dec, [missed], min_score=0.02, iou_fn=_iou, is_block=lambda c: c.query != 1)
    assert blocks.enough(missed) and not blocks.allowed("base", blue)  # a block stands in its box / none does


def test_the_best_pair_satisfies_most_roles_then_scores_best() -> None:
    red, blue, white = _cand(0, RED, 0.9), _cand(1, BLUE, 0.8), _cand(2, WHITE, 0.3)
    dec = _decisions([red, blue, white], [red, blue, white])
    plain = {"target": _ev([red, blue, white]), "base": _ev([red, blue, white])}
    assert best_pair(Checks(plain, dec, [], min_score=0.02, iou_fn=_iou, is_block=None)) == (red, blue)
    base_white = dict(plain, base=_ev([red, blue, white], color="white",
                                      shows={id(red): False, id(blue): False, id(white): True}))
    assert best_pair(Checks(base_white, dec, [], min_score=0.02, iou_fn=_iou, is_block=None)) == (red, white)
    lone = {"target": _ev([red]), "base": _ev([red])}
    assert best_pair(Checks(lone, _decisions([red], [red]), [], min_score=0.02, iou_fn=_iou, is_block=None)) is None


def test_a_role_decision_keeps_only_rivals_as_sure_and_records_its_verdicts() -> None:
    red, red2, blue = _cand(0, RED, 0.9), _cand(3, [20, 62, 60, 98], 0.5), _cand(1, BLUE, 0.8)
    ev = _ev([red, red2, blue], color="red", type_name="cube",
             shows={id(red): True, id(red2): True, id(blue): False},
             typed={id(red): True, id(red2): None, id(blue): False})
    dec = _decisions([red, red2, blue], [blue])
    checks = Checks({"target": ev, "base": _ev([blue])}, dec, [], min_score=0.02, iou_fn=_iou, is_block=None)
    out = decide_role("target", red, blue, dec["target"], checks)
    assert out.best is red and out.alternatives == ()  # red2's type is not measured as surely
    assert (out.color, out.color_fit, out.type_name, out.type_fit, out.type_in_view) == ("red", True, "cube", True, True)
    # a chosen block without the colour, and no allowed candidate that shows it: the colour is not in view
    ev_blue = _ev([blue, red], color="green", shows={id(blue): False, id(red): False})
    checks = Checks({"target": ev_blue, "base": _ev([red])}, _decisions([blue, red], [red]), [], min_score=0.02,
                    iou_fn=_iou, is_block=None)
    assert decide_role("target", blue, red, _decisions([blue, red], [red])["target"], checks).color_fit is False

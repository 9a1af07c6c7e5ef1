"""Colour verification of grounded boxes (plugins/grounding/mdetr/attributes.py): shaded block
colours are recognised, a role's wrong-colour best candidate gives way to the right one, and
phrases without a colour are left alone."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.blocks.vocabulary import COLORS
from cell.core.data.grounding import box_iou
from cell.plugins.grounding.mdetr.attributes import color_fraction, phrase_color, verify_colors
from cell.plugins.grounding.mdetr.roles import RoleCandidate, RoleDecision
from depth_stub import DepthStub

W, H = 200, 100


def _image() -> np.ndarray:
    img = np.full((H, W, 3), (120, 110, 100), np.uint8)  # a greyish-brown table
    img[20:60, 20:60] = (np.array(COLORS["red"]) * 0.7).astype(np.uint8)  # a shaded red block
    img[20:60, 120:160] = COLORS["blue"]
    img[70:95, 80:110] = COLORS["white"]
    return img


@pytest.mark.parametrize("color", list(COLORS))
def test_each_colour_is_recognised_under_shading(color: str) -> None:
    """A shaded block on a table (the classifier reads pixels against the image, which the table
    dominates) shows its colour and no other."""
    for shade in (1.0, 0.75 if color == "white" else 0.6):  # shaded white is grey: less margin
        img = np.full((120, 160, 3), (120, 110, 100), np.uint8)
        img[40:80, 60:100] = (np.array(COLORS[color]) * shade).astype(np.uint8)
        box = np.array([60.0, 40, 100, 80])
        assert color_fraction(img, box, color) > 0.9
        others = [c for c in COLORS if c != color]
        assert all(color_fraction(img, box, o) < 0.1 for o in others), (color, shade)


def _cand(q: int, box_px: list[float], score: float) -> RoleCandidate:
    return RoleCandidate(q, np.array(box_px, float) / np.array([W, H, W, H]), score)


RED, BLUE, WHITE = [20, 20, 60, 60], [120, 20, 160, 60], [80, 70, 110, 95]


def _iou(a, b) -> float:  # type: ignore[no-untyped-def]
    return box_iou(np.asarray(a), np.asarray(b))



def test_the_phrase_colour_reorders_the_candidates() -> None:
    text = "put the red cube on the blue bar"
    dec = {"target": RoleDecision(_cand(0, BLUE, 0.8), (_cand(1, RED, 0.5), _cand(2, WHITE, 0.4)), (4, 16)),
           "base": RoleDecision(_cand(0, BLUE, 0.7), (_cand(2, WHITE, 0.3),), (20, 32))}
    out = verify_colors(dec, _image(), text, _iou)
    assert out["target"].best.query == 1 and out["target"].alternatives == ()  # only red boxes remain
    assert out["base"].best.query == 0  # blue was already right


def test_the_base_never_takes_the_target_box() -> None:
    text = "put the red cube next to the red one"
    dec = {"target": RoleDecision(_cand(1, RED, 0.9), (), (4, 16)),
           "base": RoleDecision(_cand(1, RED, 0.9), (_cand(0, BLUE, 0.2),), (29, 40))}
    out = verify_colors(dec, _image(), text, _iou)
    assert out["base"].best.query == 0  # no other red box: keep the order, without the target's box


def test_no_colour_or_no_fitting_box_leaves_the_decision() -> None:
    dec = {"target": RoleDecision(_cand(0, BLUE, 0.8), (_cand(1, RED, 0.5),), (4, 15)),
           "base": RoleDecision(_cand(2, WHITE, 0.7), (), (19, 30))}
    out = verify_colors(dec, _image(), "put the cube on the block", _iou)
    assert out["target"].best.query == 0 and len(out["target"].alternatives) == 1
    out = verify_colors(dec, _image(), "put the green cube on the block", _iou)  # no green box
    assert out["target"].best.query == 0
    assert phrase_color("the golden cube") == "yellow" and phrase_color("the cube") is None
    assert phrase_color("") is None and phrase_color("something odd") is None


def test_a_swapped_pair_is_corrected_jointly() -> None:
    # the network gives the red block to the target phrase "the cube" (no colour) and would leave
    # the base "the red block" with the blue one; the joint decision swaps them
    text = "put the cube on the red block"
    red_t, blue_t = _cand(0, RED, 0.9), _cand(1, BLUE, 0.4)
    red_b, blue_b = _cand(0, RED, 0.3), _cand(1, BLUE, 0.2)
    dec = {"target": RoleDecision(red_t, (blue_t,), (4, 12), pool=(red_t, blue_t)),
           "base": RoleDecision(blue_b, (), (16, 29), pool=(red_b, blue_b))}
    out = verify_colors(dec, _image(), text, _iou)
    assert out["target"].best.query == 1 and out["base"].best.query == 0
    assert out["base"].color_fit is True
    assert out["target"].alternatives == ()  # the base's block is no rival of the target


def test_mention_score_lets_a_block_linked_to_the_wrong_phrase_take_its_colour_role() -> None:
    text = "put the white piece on the red block"
    red_t, white_t = _cand(0, RED, 0.95), _cand(2, WHITE, 0.03)
    red_b, white_b = _cand(0, RED, 0.005), _cand(2, WHITE, 0.6)
    dec = {"target": RoleDecision(red_t, (white_t,), (4, 19), pool=(red_t, white_t)),
           "base": RoleDecision(white_b, (), (23, 36), pool=(white_b, red_b))}
    out = verify_colors(dec, _image(), text, _iou, min_score=0.02)
    assert out["target"].best.query == 2 and out["base"].best.query == 0  # red's mention 0.955
    assert out["base"].color_fit is True


def test_the_phrase_type_reorders_the_candidates_and_removes_rivals() -> None:
    """"the tab" (a tongue): the best-scoring candidate measures as another type and gives way;
    a candidate whose size cannot be measured (None) still counts; rivals of the wrong type go."""
    text = "put the tab on the blue bar"
    measured = {0: "cube", 1: "tongue", 2: "cube", 3: "bar"}

    def fits(c, type_name):  # type: ignore[no-untyped-def]
        return None if c.query not in measured else measured[c.query] == type_name

    dec = {"target": RoleDecision(_cand(0, RED, 0.8), (_cand(1, WHITE, 0.6), _cand(2, [0, 0, 15, 15], 0.7)), (4, 11)),
           "base": RoleDecision(_cand(3, BLUE, 0.7), (), (15, 27))}
    out = verify_colors(dec, _image(), text, _iou, measure=DepthStub(fits=fits))
    assert out["target"].best.query == 1 and out["target"].type_fit is True
    assert out["target"].alternatives == ()  # the cubes are no rivals
    assert out["target"].type_name == "tongue" and out["base"].type_name == "bar"
    plain = verify_colors(dec, _image(), text, _iou)  # without depth: the network's ranking
    assert plain["target"].best.query == 0 and plain["target"].type_fit is None


def test_a_spatial_relation_picks_the_candidate_on_the_named_side() -> None:
    """"the cube left of the blue bar": of two cubes, the one left (camera x) of the candidate
    showing blue wins though the network prefers the other; with no anchor in view nothing is
    decided by the relation."""
    text = "put the cube left of the blue bar on the white block"
    where = {0: np.array([0.10, 0.0, 0.5]), 1: np.array([-0.10, 0.0, 0.5]), 2: np.array([0.0, 0.0, 0.5]),
             3: np.array([0.0, 0.1, 0.6])}
    left_cube, right_cube = _cand(1, [0, 0, 15, 15], 0.5), _cand(0, RED, 0.9)
    blue, white = _cand(2, BLUE, 0.2), _cand(3, WHITE, 0.8)
    dec = {"target": RoleDecision(right_cube, (left_cube,), (4, 33), pool=(right_cube, left_cube, blue, white)),
           "base": RoleDecision(white, (blue,), (37, 52), pool=(white, blue, right_cube, left_cube))}
    out = verify_colors(dec, _image(), text, _iou, measure=DepthStub(locate=lambda c: where[c.query]))
    assert out["target"].best.query == 1 and out["target"].relation_fit is True
    assert out["target"].alternatives == ()  # the other cube is on the wrong side: no rival
    no_anchor = verify_colors(dec, _image(), text.replace("blue", "green"), _iou,
                              measure=DepthStub(locate=lambda c: where[c.query]))
    assert no_anchor["target"].best.query == 0 and no_anchor["target"].relation_fit is None


def test_a_colour_is_read_on_the_block_pixels_when_given() -> None:
    """A slanted white rod lying on a green plate on the table: its box shows more plate than
    rod, so the box reads green; its own pixels (from depth) read white, not green."""
    from cell.plugins.grounding.mdetr.attributes import pixel_color_fraction

    img = np.full((180, 180, 3), (120, 110, 100), np.uint8)
    img[60:120, 60:120] = COLORS["green"]
    rows, cols = [], []
    for i in range(60):  # a 6-px-thick diagonal
        for j in range(max(0, i - 3), min(60, i + 3)):
            rows.append(60 + i)
            cols.append(60 + j)
    rows_a, cols_a = np.array(rows), np.array(cols)
    img[rows_a, cols_a] = COLORS["white"]
    box = np.array([60.0, 60, 120, 120])
    assert color_fraction(img, box, "green") > 0.5
    assert pixel_color_fraction(img, rows_a, cols_a, "white") > 0.95
    assert pixel_color_fraction(img, rows_a, cols_a, "green") == 0.0
    assert pixel_color_fraction(img, np.array([-1, 70]), np.array([5, 5]), "white") == 0.0  # off the image


def test_block_pixels_decide_the_colour_check() -> None:
    """With ``pixels`` the colour check reads each candidate's own pixels: a candidate whose box
    shows red only at its corner (another block's) no longer counts as red."""
    text = "put the red cube on the blue bar"
    wide = _cand(3, [10, 10, 70, 70], 0.9)  # its box holds the red block, its pixels are white
    dec = {"target": RoleDecision(wide, (_cand(1, RED, 0.5),), (4, 16)),
           "base": RoleDecision(_cand(0, BLUE, 0.7), (), (20, 32))}
    by_box = verify_colors(dec, _image(), text, _iou)
    assert by_box["target"].best.query == 3
    white_px = (np.arange(70, 95).repeat(30), np.tile(np.arange(80, 110), 25))
    red_px = (np.arange(20, 60).repeat(40), np.tile(np.arange(20, 60), 40))
    blue_px = (np.arange(20, 60).repeat(40), np.tile(np.arange(120, 160), 40))
    px = {3: white_px, 1: red_px, 0: blue_px}
    by_pixels = verify_colors(dec, _image(), text, _iou, measure=DepthStub(pixels=lambda c: px.get(c.query)))
    assert by_pixels["target"].best.query == 1 and by_pixels["target"].color_fit is True


def test_a_decided_anchor_outranks_undecided_ones() -> None:
    """"the piece left of the peg": the candidate the network prefers is the peg itself; another
    block whose size may or may not be a peg lies right of it. The block that measures as a peg
    is the anchor, so the piece left of it wins."""
    text = "put the piece left of the peg on the white block"
    where = {0: np.array([-0.05, 0.0, 0.4]), 1: np.array([0.0, 0.0, 0.4]), 2: np.array([0.15, 0.0, 0.4]),
             3: np.array([0.0, 0.1, 0.4])}
    fit = {0: False, 1: True, 2: None, 3: False}  # 1 measures as a peg, 2 is undecidable
    piece, peg, unsure, white = (_cand(0, [0, 0, 15, 15], 0.2), _cand(1, RED, 0.8), _cand(2, BLUE, 0.0),
                                 _cand(3, WHITE, 0.9))
    dec = {"target": RoleDecision(peg, (piece,), (4, 29), pool=(peg, piece, unsure, white)),
           "base": RoleDecision(white, (), (33, 48), pool=(white, piece, peg, unsure))}
    fits = lambda c, t: fit[c.query] if t == "peg" else None  # noqa: E731
    sure = verify_colors(dec, _image(), text, _iou, measure=DepthStub(locate=lambda c: where[c.query], fits=fits))
    assert sure["target"].best.query == 0 and sure["target"].relation_fit is True
    assert sure["target"].alternatives == ()  # the peg is the anchor, no rival


def _span(text: str, phrase: str) -> tuple[int, int]:
    i = text.index(phrase)
    return i, i + len(phrase)


def test_a_box_without_a_block_satisfies_no_role() -> None:
    """"the piece behind the green piece": the right candidate's relation cannot be confirmed
    (False) and a box in which depth shows no block has no centre (undecided). The box without a
    block does not win on the undecided relation; the network's choice stands, its relation
    check failed."""
    text = "put the piece behind the green piece on the white block"
    where = {0: np.array([0.0, 0.0, 0.40]), 1: None, 2: np.array([0.0, 0.0, 0.45]), 3: np.array([0.1, 0.0, 0.5])}
    piece, empty, green, white = (_cand(0, RED, 0.9), _cand(1, [0, 70, 15, 95], 0.01), _cand(2, BLUE, 0.05),
                                  _cand(3, WHITE, 0.9))
    img = _image()
    img[20:60, 120:160] = COLORS["green"]
    dec = {"target": RoleDecision(piece, (empty,), _span(text, "the piece behind the green piece"), pool=(piece, empty, green, white)),
           "base": RoleDecision(white, (), _span(text, "the white block"), pool=(white, piece, empty, green))}
    m = DepthStub(locate=lambda c: where[c.query], is_block=lambda c: where[c.query] is not None)
    strict = verify_colors(dec, img, text, _iou, measure=m)
    assert strict["target"].best.query == 0 and strict["target"].relation_fit is False


def test_a_merged_region_leaves_the_relation_undecided() -> None:
    """A referent whose depth pixels are merged with a neighbour's (``measured`` False) has no
    reliable centre: its relation is undecided instead of failed."""
    text = "put the piece behind the blue piece on the white block"
    where = {0: np.array([0.0, 0.0, 0.40]), 2: np.array([0.0, 0.0, 0.45]), 3: np.array([0.1, 0.0, 0.5])}
    piece, blue, white = _cand(0, RED, 0.9), _cand(2, BLUE, 0.05), _cand(3, WHITE, 0.9)
    dec = {"target": RoleDecision(piece, (), _span(text, "the piece behind the blue piece"), pool=(piece, blue, white)),
           "base": RoleDecision(white, (), _span(text, "the white block"), pool=(white, piece, blue))}
    loc = lambda c: where[c.query]  # noqa: E731
    assert verify_colors(dec, _image(), text, _iou, measure=DepthStub(locate=loc))["target"].relation_fit is False
    out = verify_colors(dec, _image(), text, _iou, measure=DepthStub(locate=loc, single_block=lambda c: c.query != 0))
    assert out["target"].relation_fit is None


def test_an_anchor_that_leaves_two_referents_is_not_the_one_meant() -> None:
    """"the stick left of the block with a groove": two candidates may be the slot block (their
    sizes are undecidable). Left of the far one lie both sticks, left of the near one only one:
    the expression names one stick, so the near one is the anchor and its stick wins over the
    one the network prefers."""
    from cell.plugins.grounding.mdetr.attributes import uniquely_denoting_anchors

    text = "put the stick left of the block with a groove on the white block"
    where = {0: np.array([-0.07, 0.0, 0.4]), 1: np.array([0.0, 0.0, 0.4]), 2: np.array([-0.05, 0.0, 0.4]),
             3: np.array([0.05, 0.0, 0.4]), 4: np.array([0.0, 0.1, 0.5])}
    fit = {0: True, 1: True, 2: None, 3: None, 4: False}
    far_stick, near_stick = _cand(0, [0, 0, 10, 10], 0.01), _cand(1, [30, 0, 40, 10], 0.9)
    near_block, far_block, white = _cand(2, [12, 0, 28, 20], 0.0), _cand(3, [170, 0, 190, 20], 0.0), _cand(4, WHITE, 0.9)
    pool = (near_stick, far_stick, near_block, far_block, white)
    dec = {"target": RoleDecision(near_stick, (far_stick,), _span(text, "the stick left of the block with a groove"), pool=pool),
           "base": RoleDecision(white, (), _span(text, "the white block"), pool=(white, *pool[:4]))}
    fits = lambda c, t: fit[c.query] if t == "peg" else (None if c.query in (2, 3) else False)  # noqa: E731
    out = verify_colors(dec, _image(), text, _iou, measure=DepthStub(locate=lambda c: where[c.query], fits=fits))
    assert out["target"].best.query == 0 and out["target"].relation_fit is True
    anchors = [(near_block, where[2]), (far_block, where[3])]
    sticks = [(near_stick, where[1]), (far_stick, where[0])]
    assert uniquely_denoting_anchors("left", anchors, sticks, _iou) == {2}
    assert uniquely_denoting_anchors("right", anchors, sticks, _iou) == {2}  # right of the near block: one stick


def test_a_block_the_network_missed_takes_the_role_its_colour_names() -> None:
    """"the white cube": the network proposed boxes on the red and blue blocks only; a depth
    proposal (score 0) on the white block shows the colour and takes the target role. Without
    the proposal no box shows white: the colour verdict is False (a refusal)."""
    text = "put the white cube on the blue bar"
    dec = {"target": RoleDecision(_cand(0, RED, 0.9), (), (4, 18), pool=(_cand(0, RED, 0.9), _cand(1, BLUE, 0.1))),
           "base": RoleDecision(_cand(1, BLUE, 0.8), (), (22, 34), pool=(_cand(1, BLUE, 0.8), _cand(0, RED, 0.1)))}
    m = DepthStub()
    missed = _cand(7, WHITE, 0.0)
    out = verify_colors(dec, _image(), text, _iou, measure=m, extra=(missed,))
    assert out["target"].best.query == 7 and out["target"].color_fit is True
    assert out["base"].best.query == 1
    alone = verify_colors(dec, _image(), text, _iou, measure=m)
    assert alone["target"].color_fit is False


def test_a_missed_block_takes_no_role_its_phrase_says_nothing_checkable_about() -> None:
    """"the piece" names neither colour nor type: a depth proposal has nothing to show, so the
    network's choice stands even when depth finds no block in its box."""
    text = "put the piece on the blue bar"
    dec = {"target": RoleDecision(_cand(0, RED, 0.9), (), (4, 13)),
           "base": RoleDecision(_cand(1, BLUE, 0.8), (), (17, 29))}
    out = verify_colors(dec, _image(), text, _iou, measure=DepthStub(), extra=(_cand(7, WHITE, 0.0),))
    assert out["target"].best.query == 0


def test_a_colour_shown_only_by_blocks_of_another_type_is_not_in_view() -> None:
    """"the white tongue": the chosen box is red, and the only white block measures as a cube:
    no block in view is a white tongue (colour verdict False), rather than the red box kept."""
    text = "put the white tongue on the blue bar"
    measured = {0: "tongue", 1: "bar", 2: "cube"}
    dec = {"target": RoleDecision(_cand(0, RED, 0.9), (_cand(2, WHITE, 0.3),), (4, 20)),
           "base": RoleDecision(_cand(1, BLUE, 0.8), (), (24, 36))}
    m = DepthStub(fits=lambda c, t: measured[c.query] == t)
    out = verify_colors(dec, _image(), text, _iou, measure=m)
    assert out["target"].color_fit is False


def test_a_box_without_depth_is_undecided_not_empty() -> None:
    """A candidate whose box has no depth (nearer than the camera's minimum range) is a block of
    undecidable type for the checks, its colour read on the box; a box of measured empty table
    holds no block."""
    from cell.plugins.grounding.mdetr.grounder import DepthMeasure

    K = np.array([[300.0, 0, W / 2], [0, 300.0, H / 2], [0, 0, 1]])
    depth = np.full((H, W), 0.5, np.float32)
    depth[:, :100] = 0.0  # the left half: no depth
    m = DepthMeasure(depth, K)
    blind, table = _cand(0, RED, 0.9), _cand(1, BLUE, 0.9)
    assert m.unmeasured(blind) and m.is_block(blind) and m.fits(blind, "cube") is None
    assert not m.unmeasured(table) and not m.is_block(table) and m.fits(table, "cube") is False
    text = "put the red cube on the blue bar"
    dec = {"target": RoleDecision(blind, (), (4, 16)), "base": RoleDecision(_cand(2, WHITE, 0.8), (), (20, 32))}
    out = verify_colors(dec, _image(), text, _iou, measure=m)
    assert out["target"].best.query == 0 and out["target"].color_fit is True


def test_a_block_whose_type_depth_confirms_wins_over_one_it_cannot_measure() -> None:
    """"the white bar" with two white blocks in view: one cut by the image border (its size says
    nothing, None) that the network prefers, and the whole bar (its size fits): the bar is the
    target, and without depth the network's ranking stands."""
    text = "put the white bar left of the blue cube"
    img = _image()
    img[5:30, 180:200] = COLORS["white"]  # a white block at the right border
    cut, bar, cube = _cand(0, [180, 5, 200, 30], 0.9), _cand(1, WHITE, 0.5), _cand(2, BLUE, 0.8)

    def fits(c, type_name):  # type: ignore[no-untyped-def]
        return {0: None, 1: type_name == "bar", 2: type_name == "cube"}[c.query]

    dec = {"target": RoleDecision(cut, (bar,), _span(text, "the white bar"), pool=(cut, bar, cube)),
           "base": RoleDecision(cube, (), _span(text, "the blue cube"), pool=(cube, cut, bar))}
    out = verify_colors(dec, img, text, _iou, measure=DepthStub(fits=fits))
    assert out["target"].best.query == 1 and out["target"].type_fit is True
    assert out["base"].best.query == 2
    plain = verify_colors(dec, img, text, _iou)
    assert plain["target"].best.query == 0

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

W, H = 200, 100


def _image() -> np.ndarray:
    img = np.full((H, W, 3), (120, 110, 100), np.uint8)  # a greyish-brown table
    img[20:60, 20:60] = (np.array(COLORS["red"]) * 0.7).astype(np.uint8)  # a shaded red block
    img[20:60, 120:160] = COLORS["blue"]
    img[70:95, 80:110] = COLORS["white"]
    return img


@pytest.mark.parametrize("color", list(COLORS))
def test_each_colour_is_recognised_under_shading(color: str) -> None:
    for shade in (1.0, 0.75 if color == "white" else 0.6):  # shaded white is grey: less margin
        img = np.full((40, 40, 3), (np.array(COLORS[color]) * shade).astype(np.uint8), np.uint8)
        box = np.array([0.0, 0, 40, 40])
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

"""A place said right after a reference, which the reader left out of it, as evidence for a tie."""

from __future__ import annotations

import pytest

from cell.core.reader.place_after import place_after
from cell.core.reader.reader import ReadReference


def _ref(text: str, words: str, anchor: str | None = None) -> ReadReference:
    s = text.index(words)
    a = None
    if anchor is not None:
        a0 = text.index(anchor, s)
        a = (a0, a0 + len(anchor))
    return ReadReference(span=(s, s + len(words)), color=None, type=None, relation=None, anchor_color=None,
                         anchor_type=None, anchor_span=a, p_span=1.0)


@pytest.mark.parametrize("text,words,other,want", [
    ("put it under the blue cylinder in the middle, on its bottom side. Not the blue one in the corner.",
     "the blue cylinder", None, "middle"),
    ("stack the yellow slab, the one up at the top not the other yellow, onto the red bar",
     "the yellow slab", "the red bar", "top"),
    ("move it just below the white box with the hole at upper right (not the holed one near the bottom)",
     "the white box with the hole", None, "top right"),
    ("pop it on top of the purple cube, the upper one near the blue thing, not the purple one lower down",
     "the purple cube", None, "top"),
    ("set it left of the red block with slit, the lower red one.", "the red block", None, "bottom"),
    ("put the green cube under the white slab in the middle", "the white slab in", None, "middle"),
    # "leave" as the verb that places the block is no negation
    ("bring the cube over and leave it on the blue cylinder in the middle", "the blue cylinder", None, "middle"),
])
def test_a_place_after_the_reference_is_found(text, words, other, want):
    o = _ref(text, other) if other else None
    assert place_after(_ref(text, words), text, o) == want


@pytest.mark.parametrize("text,words,other", [
    # a relation, not a place
    ("take the green cube and put it to the left of the red block", "the green cube", "the red block"),
    ("the flat green piece, the small plate-looking one, um, move it over to the right side of the little peg",
     "the flat green piece", None),
    ("the flat green piece goes to the right side of the little peg", "the flat green piece", None),
    # the words after the reference belong to the other reference
    ("put the green cube under the blue cylinder on the right", "the green cube", "the blue cylinder"),
    # a negation: the place is the other block's
    ("put it on the blue cylinder, not the blue one in the corner", "the blue cylinder", None),
    ("put it on the blue cylinder and then push it to the right", "the blue cylinder", None),
    # the reference itself is said under a negation: no evidence for the role it was given
    ("stack it on the orange cylinder; leave the orange cylinder on the right alone",
     "the orange cylinder on", None),
    ("put it on top of the block, not the blue cylinder in the middle", "the blue cylinder", None),
    ("set it beside the cube rather than the red bar at the top", "the red bar", None),
    # another sentence
    ("put it on the blue cylinder. The red one on the left stays.", "the blue cylinder", None),
    # a place adjective that is not "the ... one"
    ("put it on the blue cylinder right away", "the blue cylinder", None),
])
def test_no_place_where_the_words_do_not_say_it(text, words, other):
    o = _ref(text, other) if other else None
    assert place_after(_ref(text, words), text, o) is None


def test_the_words_after_an_anchor_are_looked_at():
    text = "the pin next to the green cube on the right"
    ref = _ref(text, "the pin next to", anchor="the green cube")
    assert place_after(ref, text) == "right"
    far = "the pin " + "very " * 20 + "much on the right"
    assert place_after(_ref(far, "the pin"), far) is None  # more than MAX_WORDS words away


DEVELOPMENT_SCENES = (3043, 3214, 3245, 3247)
"""Scenes of the operator development set (``benchmarks/blind_set/dev.jsonl``) whose reference the
reader ends before the place the speaker gives, with a look-alike in view."""


def test_a_place_after_the_reference_settles_operator_sentences_through_ground(monkeypatch):
    """Through ``ground`` on the first survey view of each scene: with the evidence both boxes hit the
    true blocks; without it (the reader's place only) each of them is refused as ambiguous."""
    import json
    from pathlib import Path

    from cell.core.data.grounding import box_iou
    from cell.core.errors import AmbiguousReference
    from cell.core.session import open_session
    from cell.plugins.grounding.mdetr import grounder as grounder_module

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "blind_set" / "dev.jsonl"
    items = {it["scene"]: it for it in map(json.loads, path.read_text().splitlines()) if it}
    session = open_session(plugins="mdetr,pybullet", needed=("grounding", "driver"))
    pipe = session.pipeline()
    driver, grounder = pipe.stages["driver"], pipe.stages["grounding"]
    driver.setup()
    grounder.setup()
    oracle = session.plugins.hook.cell_make_oracle(driver=driver)
    try:
        for scene in DEVELOPMENT_SCENES:
            it = items[scene]
            oracle.target_type = it["target_type"]
            oracle.reset(scene)
            obs = driver.capture()
            truth = oracle.true_grounding((obs.width, obs.height))
            g = grounder.ground(obs, it["instruction"])
            assert box_iou(g.target.box_xyxy, truth.target.box_xyxy) >= 0.5, (scene, it["instruction"])
            assert box_iou(g.base.box_xyxy, truth.base.box_xyxy) >= 0.5, (scene, it["instruction"])
            with monkeypatch.context() as m:
                m.setattr(grounder_module, "place_after", lambda *a, **k: None)
                with pytest.raises(AmbiguousReference):
                    grounder.ground(obs, it["instruction"])
    finally:
        grounder.close()
        driver.close()

"""Mentions of blocks in free text and the role tagger's decoding over them
(core/language/mentions.py, plugins/grounding/mdetr/spans.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cell.core.language.mentions import find_mentions, governed_by
from cell.plugins.grounding.mdetr.spans import decode_roles


def _words(text: str) -> tuple[np.ndarray, torch.Tensor]:
    """Word-level "token" offsets of ``text`` and a full text mask."""
    import re
    offs = np.array([[m.start(), m.end()] for m in re.finditer(r"\S+", text)], int)
    return offs, torch.ones(len(offs), dtype=torch.bool)


def _probs(text: str, offs: np.ndarray, spans: dict[str, tuple[int, int]], confidence: float = 0.9) -> torch.Tensor:
    """A tagger that labels the words inside ``spans`` with ``confidence``."""
    p = torch.full((len(offs), 3), (1 - confidence) / 2)
    p[:, 0] = confidence
    for j, (s, e) in enumerate(offs):
        for role, k in (("target", 1), ("base", 2)):
            if role in spans and s >= spans[role][0] and e <= spans[role][1]:
                p[j] = (1 - confidence) / 2
                p[j, k] = confidence
    return p


def test_mentions_follow_the_vocabulary_not_the_frame() -> None:
    text = "Onto the crimson cube left of the navy bar, would you lower the rod that is golden?"
    found = [m.text for m in find_mentions(text)]
    assert "the crimson cube left of the navy bar" in found
    assert "the crimson cube" in found and "the navy bar" in found
    assert "the rod that is golden" in found
    assert not any("," in m or "?" in m for m in found)
    rel = next(m for m in find_mentions(text) if m.text == "the crimson cube left of the navy bar").expr
    assert (rel.type, rel.color, rel.relation.kind, rel.relation.anchor.type) == ("cube", "red", "left", "bar")
    assert find_mentions("grab that thing over there") == []


def test_governed_by_reads_the_words_before_a_mention() -> None:
    text = "into the socket, lower the stick"
    socket, stick = [m for m in find_mentions(text)]
    assert governed_by(text, socket, ("into",)) and not governed_by(text, socket, ("lower",))
    assert governed_by(text, stick, ("lower",)) and not governed_by(text, stick, ("into",))
    assert not governed_by("reinto the socket", find_mentions("reinto the socket")[0], ("into",))


def test_decoding_snaps_a_cut_phrase_to_the_whole_mention() -> None:
    text = "put the violet channel block into the red cube"
    offs, mask = _words(text)
    # the tagger forgets "block" of the target and gives "the" of the base to nobody
    t0, b0 = text.index("the violet"), text.index("red cube")
    probs = _probs(text, offs, {"target": (t0, text.index(" block")), "base": (b0, len(text))})
    dec = decode_roles(text, probs, mask, offs)
    assert dec is not None
    assert dec.target.text == "the violet channel block" and dec.base.text == "the red cube"


def test_decoding_never_gives_both_roles_overlapping_mentions() -> None:
    text = "place the key in front of the navy block behind the peg"
    offs, mask = _words(text)
    everything = (text.index("the key"), len(text))
    probs = _probs(text, offs, {"target": everything, "base": everything})
    dec = decode_roles(text, probs, mask, offs)
    assert dec is not None and not dec.target.overlaps(dec.base)


@pytest.mark.parametrize("text, target, base", [
    ("into the socket, lower the stick.", "the stick", "the socket"),
    ("To the right of the blue bar, position the red cube", "the red cube", "the blue bar"),
    ("lower the stick into the socket", "the stick", "the socket"),
])
def test_the_phrasing_cue_overrides_a_tagger_that_reads_word_order(text: str, target: str, base: str) -> None:
    offs, mask = _words(text)
    ms = find_mentions(text)
    first, second = ms[0], ms[-1]
    # a tagger that learned "first mention = target, second = base"
    probs = _probs(text, offs, {"target": (first.start, first.end), "base": (second.start, second.end)})
    cued = decode_roles(text, probs, mask, offs)
    assert (cued.target.text, cued.base.text) == (target, base)


def test_ties_in_the_cue_leave_the_roles_to_the_tagger() -> None:
    text = "with the green piece in hand, mate it with the purple block"
    offs, mask = _words(text)
    g = (text.index("the green"), text.index(" in hand"))
    v = (text.index("the purple"), len(text))
    probs = _probs(text, offs, {"target": g, "base": v})
    dec = decode_roles(text, probs, mask, offs)
    assert (dec.target.text, dec.base.text) == ("the green piece", "the purple block")
    swapped = _probs(text, offs, {"base": g, "target": v})
    dec = decode_roles(text, swapped, mask, offs)
    assert (dec.target.text, dec.base.text) == ("the purple block", "the green piece")


def test_free_text_without_two_mentions_is_left_to_the_tagger() -> None:
    text = "put that thing over there"
    offs, mask = _words(text)
    assert decode_roles(text, _probs(text, offs, {}), mask, offs) is None


def test_the_action_is_read_outside_the_references() -> None:
    from cell.plugins.grounding.mdetr.spans import phrasing_outside

    text = "I want you to put the yellow piece in front of the violet channel block upon the purple slotted block."
    t = "the yellow piece in front of the violet channel block"
    b = "the purple slotted block"
    spans = [(text.index(t), text.index(t) + len(t)), (text.index(b), text.index(b) + len(b))]
    assert phrasing_outside(text, []).action == "front"  # the relation inside the target phrase
    assert phrasing_outside(text, spans).action == "stack"
    offs, mask = _words(text)
    # the tagger gets the phrases right: the cue, read outside them, agrees (put ... upon)
    probs = _probs(text, offs, {"target": spans[0], "base": spans[1]}, confidence=0.6)
    dec = decode_roles(text, probs, mask, offs)
    assert (dec.target.text, dec.base.text) == (t, b)


def test_a_relation_anchor_is_no_phrase_of_its_own() -> None:
    """"the cylinder in front of the ivory cylinder is the base": a tagger that marks only the
    anchor "the ivory cylinder" as base still gets the whole relational reference as the base
    phrase. A longer reading that runs into the other phrase
    ("the peg in front of the red block") does not stop "the peg" from being the target."""
    text = "the cylinder in front of the ivory cylinder is the base: place the square block behind it"
    offs, mask = _words(text)
    anchor, target = text.index("the ivory"), text.index("the square")
    probs = _probs(text, offs, {"target": (target, target + len("the square block")),
                                "base": (anchor, anchor + len("the ivory cylinder"))})
    strict = decode_roles(text, probs, mask, offs)
    assert strict is not None and strict.base.text == "the cylinder in front of the ivory cylinder"
    assert strict.target.text == "the square block"
    text = "place the peg in front of the red block"
    offs, mask = _words(text)
    probs = _probs(text, offs, {"target": (text.index("the peg"), text.index(" in front")),
                                "base": (text.index("the red"), len(text))})
    dec = decode_roles(text, probs, mask, offs)
    assert dec is not None and (dec.target.text, dec.base.text) == ("the peg", "the red block")

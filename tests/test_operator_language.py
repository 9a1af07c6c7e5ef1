"""The operator-language generator: exact spans, honest labels, a held-out variety by construction."""

from __future__ import annotations

import re

import numpy as np
import pytest

from cell.core.errors import ValidationError
from cell.core.language import lexicon as lx
from cell.core.language.operator import generate_operator_example, generate_operator_examples
from cell.core.reader.labels import IGNORE, token_tags


def _lists():
    for name in ("NOUNS", "COLOR_WORDS", "RELATION_WORDS", "VERBS", "PREPS", "PLACES", "SIDE_COMPLEMENTS",
                 "PLACE_ADJECTIVES", "SHAPE_WORDS", "OPENING_DESCRIPTIONS"):
        for key, items in getattr(lx, name).items():
            yield f"{name}[{key}]", items
    for name in ("GENERIC_NOUNS", "SHAPE_NOUNS", "SIZE_WORDS", "UNPLACED", "PICKUP", "OPENERS", "CLOSERS", "BESIDE", "CLARIFY",
                 "PURPOSES", "PREAMBLES", "AMBIGUOUS_NOUNS", "POSTURES", "NEAR_WORDS", "RELATIVE_PLACES",
                 "EXCLUSIONS", "APPOSITIVES"):
        yield name, getattr(lx, name)


@pytest.mark.parametrize("name,items", list(_lists()))
def test_every_list_keeps_a_part_out_of_training(name, items):
    train, held = set(lx.part(items, "train")), set(lx.part(items, "held_out"))
    assert held and train, name
    assert not train & held, name
    assert train | held == set(items), name


def test_unknown_variety_is_refused():
    with pytest.raises(ValidationError):
        lx.part(("a", "b"), "test")
    with pytest.raises(ValidationError):
        generate_operator_example(np.random.default_rng(0), "novel")


def test_same_seed_same_sentences():
    a = [e.text for e in generate_operator_examples(50, 11)]
    b = [e.text for e in generate_operator_examples(50, 11)]
    c = [e.text for e in generate_operator_examples(50, 12)]
    assert a == b and a != c


def test_spans_cover_whole_words_and_anchors_lie_inside():
    for e in generate_operator_examples(800, 3):
        r = e.reading
        if r.action is None:
            assert r.target is None and r.base is None
            continue
        spans = []
        for ref in (r.target, r.base):
            s, t = ref.span
            assert 0 <= s < t <= len(e.text)
            assert s == 0 or not e.text[s - 1].isalnum(), (e.text, ref)
            assert t == len(e.text) or not e.text[t].isalnum(), (e.text, ref)
            if ref.anchor_span is not None:
                assert s <= ref.anchor_span[0] < ref.anchor_span[1] <= t
                assert ref.relation is not None
            assert ref.place is None or ref.relation is None
            spans.append((s, t))
        (a0, a1), (b0, b1) = spans
        assert a1 <= b0 or b1 <= a0, e.text  # the two references never overlap


def test_held_out_words_never_reach_the_training_variety():
    """Nouns only the held-out part of a list has (in no training list anywhere) never appear
    in training sentences, and do appear in held-out ones."""
    train_words = set()
    for _, items in _lists():
        for x in lx.part(items, "train"):
            train_words.update(x.lower().split())
    held_only = {x for items in lx.NOUNS.values() for x in lx.part(items, "held_out")
                 if " " not in x and x not in train_words}
    assert len(held_only) >= 5
    pattern = re.compile(r"\b(" + "|".join(sorted(held_only)) + r")\b")
    train_hits = sum(bool(pattern.search(e.text.lower())) for e in generate_operator_examples(2000, 5, "train")
                     if e.source == "operator")
    held_hits = sum(bool(pattern.search(e.text.lower())) for e in generate_operator_examples(2000, 5, "held_out")
                    if e.source == "operator")
    assert train_hits == 0
    assert held_hits > 50


def test_joining_verbs_follow_the_base_named():
    from cell.core.language.operator import _joining_action

    assert _joining_action("put", "into", "hole_block", "combine") == "insert"
    assert _joining_action("slide", "into", "slot_block", "insert") == "combine"
    assert _joining_action("join", "with", None, "insert") == "combine"
    assert _joining_action("join", "with", "hole_block", "combine") == "insert"
    assert _joining_action("stick", "into the slot of", None, "insert") == "combine"


def test_every_action_and_negative_kind_is_generated():
    ex = generate_operator_examples(3000, 8)
    actions = {e.reading.action for e in ex}
    sources = {e.source for e in ex}
    assert actions == {None, "insert", "combine", "stack", "front", "back", "left", "right"}
    assert {"operator", "template", "question", "chatter", "unsupported", "nonsense", "destination"} <= sources


def test_token_tags_mark_each_reference():
    from cell.core.language.operator import OperatorExample, Reading, RefReading

    text = "put the red cube left of the bar on the blue box"
    e = OperatorExample(text, Reading("stack", RefReading((4, 32), "red", "cube", "left", None, "bar", (25, 32)),
                                      RefReading((36, 48), "blue", "cube")), "test")
    # offsets of the words, plus a special token at each end
    words = [(m.start(), m.end()) for m in re.finditer(r"\S+", text)]
    offsets = np.array([(0, 0), *words, (0, 0)])
    tags = token_tags(offsets, e)
    assert tags[0] == IGNORE and tags[-1] == IGNORE
    named = [t for t in tags[1:-1]]
    # put the red cube left of the bar on the blue box
    assert named == [0, 1, 1, 1, 1, 1, 2, 2, 0, 3, 3, 3]


def test_a_side_said_after_the_base_decides_the_action_and_asides_stay_outside_the_references():
    """"next to the bar, on its left" is a left placement; "(not the red one)" belongs to no
    reference; picture words ("above", "below") are front and back, never a stack."""
    ex = [e for e in generate_operator_examples(6000, 11, "train") if e.source == "operator"]
    beside = [e for e in ex if re.search(r"\b(next to|beside|alongside)\b", e.text.lower())
              and e.reading.action in ("front", "back", "left", "right")]
    assert len(beside) > 100
    cue = {"front": r"top|upper|above|front|near|ahead|before|up|camera|robot", "left": "left", "right": "right",
           "back": r"bottom|lower|below|under|beneath|behind|back|rear|far|beyond|past|down|away"}
    said = []
    for e in beside[:300]:
        outside = e.text.lower()
        for ref in sorted((e.reading.target, e.reading.base), key=lambda r: -r.span[0]):
            outside = outside[:ref.span[0]] + " " + outside[ref.span[1]:]
        said.append(bool(re.search(cue[e.reading.action], outside)))
    assert np.mean(said) > 0.9  # the rest: the side word carries a typo ("on the lfet of")
    asides = [e for e in ex if "not the" in e.text.lower()]
    assert asides
    for e in asides:
        for ref in (e.reading.target, e.reading.base):
            assert "not the" not in e.text[ref.span[0]:ref.span[1]].lower(), e.text
    # said outside both references (inside one, "the box right below it" places a block and is no action;
    # a remark about a block that takes no part may say it too: the rest of the 0.8 below; by chance,
    # two actions in seven are front or back)
    above = []
    for e in ex:
        outside = e.text.lower()
        for ref in sorted((e.reading.target, e.reading.base), key=lambda r: -r.span[0]):
            outside = outside[:ref.span[0]] + " | " + outside[ref.span[1]:]
        if re.search(r"\b(just above|right below|underneath)\b", outside):
            above.append(e)
    assert len(above) > 50
    side = [e.reading.action in ("front", "back") for e in above]
    assert np.mean(side) > 0.8, [e.text for e in above if e.reading.action not in ("front", "back")][:3]


def test_a_look_alike_said_by_its_place_means_the_colour_and_type_the_remark_named():
    """"there are two green cubes. take the left one …": the reference names no colour, yet its
    label is the remark's colour, said earlier in the sentence; twins name both references so."""
    said_before = missing = twins = 0
    for e in generate_operator_examples(8000, 11, "train"):
        r = e.reading
        if e.source != "operator":
            continue
        anaphors = []
        for ref in (r.target, r.base):
            words = e.text[ref.span[0]:ref.span[1]].lower()
            if re.match(r"^(the|that) ((\S+ )?one|piece)\b", words) and ref.color is not None and ref.place:
                if not any(re.search(rf"\b{re.escape(c)}\b", words) for c in lx.COLOR_WORDS[ref.color]):
                    anaphors.append(ref)
        for ref in anaphors:
            before = e.text[:ref.span[0]].lower()
            said_before += 1
            missing += not any(c in before for c in lx.COLOR_WORDS[ref.color])  # a typo may hide it
        if len(anaphors) == 2:
            assert (r.target.color, r.target.type) == (r.base.color, r.base.type), e.text
            assert r.target.place != r.base.place, e.text
            twins += 1
    assert said_before > 30 and twins > 3
    assert missing <= 0.1 * said_before


def test_a_base_called_by_its_shape_after_its_opening_is_the_holed_or_slotted_block():
    """"into the hole in the blue box": the box is the holed block (mostly: a request may also
    name a cube's hole that it does not have)."""
    found = holed = 0
    for e in generate_operator_examples(30000, 12, "train"):
        r = e.reading
        if e.source != "operator" or r.base is None:
            continue
        base = e.text[r.base.span[0]:r.base.span[1]].lower()
        before = e.text[:r.base.span[0]].lower()
        if r.target is not None and r.target.span[1] <= r.base.span[0]:  # the words between the two references
            before = e.text[r.target.span[1]:r.base.span[0]].lower()
        if re.search(r"\b(box|square base|big block)$", base) and re.search(r"\b(hole|opening)\b (in|of|on top of)\s*$",
                                                                            before):
            assert r.action == "insert", e.text
            found += 1
            holed += r.base.type == "hole_block"
    assert found > 10 and holed >= 0.6 * found


@pytest.fixture(scope="module")
def described():
    """Training requests of the operator generator with their references' words."""
    out = []
    for e in generate_operator_examples(12000, 21, "train"):
        if e.source != "operator":
            continue
        for ref in (e.reading.target, e.reading.base):
            out.append((e, ref, e.text[ref.span[0]:ref.span[1]].lower()))
    return out


def test_a_shape_word_names_the_type_a_noun_of_several_types_does_not(described):
    """"the long flat box" is a bar and "the thin board" a tongue: with a noun that fits several
    types, the shape word before it (the longest that matches) decides the label."""
    nouns = "|".join(re.escape(n) for n in lx.part(lx.AMBIGUOUS_NOUNS, "train"))
    shapes = sorted(((w, kind) for kind, words in lx.SHAPE_WORDS.items() for w in lx.part(words, "train")),
                    key=lambda x: -len(x[0]))
    found: dict[str, list[bool]] = {}
    for e, ref, words in described:
        if re.search(r"\b(hole|opening|slot|groove|channel|notch)\b", e.text[:ref.span[0]].lower()[-30:]):
            continue  # "into the groove of the square piece": the opening named before it says the type
        for w, kind in shapes:
            if re.match(rf"^(the |that |this |a |your )?(\S+ )?{re.escape(w)} (\S+ )?({nouns})$", words):
                # the word before the shape word must not make a longer shape word of another type
                if not any(x != w and x.endswith(" " + w) and re.search(rf"\b{re.escape(x)}\b", words) for x, _ in shapes):
                    found.setdefault(kind, []).append(ref.type == kind)
                break
    assert set(found) == set(lx.SHAPE_WORDS), found.keys()
    for kind, right in found.items():
        assert len(right) >= 5 and np.mean(right) > 0.95, (kind, len(right), np.mean(right))


def test_a_posture_of_a_type_names_it_where_the_noun_does_not(described):
    """"the red piece standing on its edge" is a tongue: a posture only one type takes names it."""
    checked = 0
    for kind, postures in lx.TYPE_POSTURES.items():
        pos = "|".join(re.escape(x) for x in lx.part(postures, "train"))
        generic = "|".join(re.escape(x) for x in lx.part(lx.GENERIC_NOUNS, "train"))
        for e, ref, words in described:
            if re.match(rf"^(the |that |this |a |your )?\S+ ({generic}) ({pos})$", words) and ref.color is not None:
                assert ref.type == kind, e.text
                checked += 1
    assert checked > 5


def test_a_second_description_after_a_reference_says_its_place(described):
    """"the yellow slab, the one up at the top": the appositive is part of the reference and its
    place is the reference's."""
    found = 0
    for e, ref, words in described:
        m = re.search(r", the one (.+)$", words)
        if m is None or ref.relation is not None:
            continue
        tail = m.group(1).strip(" )")
        places = [p for p, phrases in lx.PLACES.items() if any(tail == x for x in lx.part(phrases, "train"))]
        if len(places) == 1:
            found += 1
            assert ref.place == places[0], e.text
    assert found > 30


def test_remarks_about_other_blocks_stay_outside_the_references():
    """"the red cube is not involved", "leave the white slab where it is": a block that takes no
    part is named outside both references, and the request keeps its action."""
    ex = [e for e in generate_operator_examples(8000, 23, "train") if e.source == "operator"]
    marks = re.compile(r"\b(is not involved|stays where it is|stays put|do not confuse it with|leave .+ where it is)\b")
    hits = [e for e in ex if marks.search(e.text.lower())]
    assert len(hits) > 30
    for e in hits:
        assert e.reading.action is not None
        for ref in (e.reading.target, e.reading.base):
            words = e.text[ref.span[0]:ref.span[1]].lower()
            assert not marks.search(words), e.text


def test_a_block_placed_from_the_other_by_a_pronoun_is_no_relation_and_no_action(described):
    """"the purple box right above it": part of the reference, no relation is read from it, and
    the request's action does not become front or back because of it."""
    rel = "|".join(re.escape(x) for x in lx.part(lx.RELATIVE_PLACES, "train"))
    pattern = re.compile(rf"\b({rel})$")
    hits = [(e, ref) for e, ref, words in described if pattern.search(words)]
    assert len(hits) > 30
    assert all(ref.relation is None and ref.anchor_span is None for _, ref in hits)
    actions = {e.reading.action for e, _ in hits}
    assert {"stack", "insert", "combine"} & actions and {"front", "back"} & actions


def test_a_base_that_names_no_type_has_the_opening_the_preposition_names():
    """"into the slot of the red block": the block meant has a slot, whatever noun says it."""
    found = 0
    for e in generate_operator_examples(20000, 27, "train"):
        r = e.reading
        if e.source != "operator" or r.base is None:
            continue
        before = e.text[:r.base.span[0]].lower()
        m = re.search(r"\b(slot|groove|channel|notch|hole|opening)\b (in|of|on)\s*$", before)
        if m is None or r.base.span[0] < r.target.span[0]:
            continue
        words = e.text[r.base.span[0]:r.base.span[1]].lower()
        colour = re.fullmatch(r"(the |that |this |a |your )?(\S+) (block|one|piece|thing)", words)
        if colour and any(colour.group(2) in shades for shades in lx.COLOR_WORDS.values()):
            found += 1  # a colour and a generic noun: the look-alikes of a remark never say their colour again
            assert r.base.type == ("hole_block" if m.group(1) in ("hole", "opening") else "slot_block"), e.text
    assert found > 20


def test_a_reference_among_a_pair_says_its_place_colour_and_type(described):
    """"the lower of the two blue bars": the place is the adjective's, colour and type the plural's."""
    from cell.core.language.operator import _plural

    assert (_plural("box"), _plural("block with the slot"), _plural("key")) == ("boxes", "blocks with the slot", "keys")
    found = 0
    for kind, adjectives in lx.PLACE_ADJECTIVES.items():
        adj = "|".join(re.escape(x) for x in lx.part(adjectives, "train"))
        for e, ref, words in described:
            if re.match(rf"^the ({adj}) (one )?of (the two|both|the 2) ", words):
                assert ref.place == kind, e.text
                found += 1
    assert found > 20

"""Tests of the CLEVR-Ref+-style instruction generator (cell.core.language)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import string
from types import SimpleNamespace

import numpy as np
import pytest

from cell.core.blocks.vocabulary import BLOCK_TYPES, COLORS, UnknownBlockError, UnknownColorError
from cell.core.data.actions import ACTIONS
from cell.core.errors import InstructionError, ValidationError
from cell.core.language.errors import (BlockNotInSceneError, DuplicateBlockIdError, NoUniqueReferenceError,
                                       SameBlockError, TemplateSplitError, UnknownActionError,
                                       UnknownPhraseError, UnknownSplitError, UnknownTemplateError)
from cell.core.language.instruction import Instruction, generate_instruction
from cell.core.language.parsing import parse_expression
from cell.core.language.phrases import PHRASES, match_action, phrase_to_action, phrasings
from cell.core.language.referring import (RELATION_MARGIN_M, RefExp, Relation, denotes_uniquely,
                                          referring_expressions, render, resolve)
from cell.core.language.scene import SceneBlock
from cell.core.language.templates import SPLITS, TEMPLATE_SPLITS, TEMPLATES, Template, fill, get_template

M = RELATION_MARGIN_M


def _random_scene(rng: np.random.Generator) -> list[SceneBlock]:
    """2–8 blocks; small type/colour pools and explicit copies so identical duplicates are common."""
    n = int(rng.integers(2, 9))
    types = list(rng.choice(BLOCK_TYPES, size=int(rng.integers(2, 8)), replace=False))
    colors = list(rng.choice(list(COLORS), size=int(rng.integers(2, 8)), replace=False))
    blocks: list[SceneBlock] = []
    for i in range(n):
        if blocks and rng.random() < 0.3:  # identical duplicate of an earlier block, close to it
            src = blocks[int(rng.integers(len(blocks)))]
            t, c = src.type, src.color
            pos = np.array(src.position_cam) + rng.normal(0.0, 0.03, 3)
        else:
            t, c = str(rng.choice(types)), str(rng.choice(colors))
            pos = np.array([rng.uniform(-0.2, 0.2), rng.uniform(0.05, 0.15), rng.uniform(0.4, 0.8)])
        blocks.append(SceneBlock(id=int(10 + 3 * i), type=str(t), color=str(c), position_cam=pos))
    return blocks


def _brute_denotes(expr: RefExp, scene: list[SceneBlock]) -> list[int]:
    """Independent evaluation: blocks matching the attributes and, if any, the relation by margin 0."""
    def attr(b: SceneBlock, e: RefExp) -> bool:
        return (e.type in (None, b.type)) and (e.color in (None, b.color))

    out = [b for b in scene if attr(b, expr)]
    if expr.relation is not None:
        anchors = [b for b in scene if attr(b, expr.relation.anchor)]
        assert len(anchors) == 1, "anchor must be unique"
        a = anchors[0]
        axis = {"left": (0, -1), "right": (0, 1), "front": (2, -1), "behind": (2, 1)}[expr.relation.kind]
        out = [b for b in out if b.id != a.id
               and axis[1] * (b.position_cam[axis[0]] - a.position_cam[axis[0]]) > 0.0]
    return [b.id for b in out]


def _sample(n: int, seed: int, split: str) -> tuple[list[tuple[list[SceneBlock], Instruction]], int]:
    rng = np.random.default_rng(seed)
    out, failures = [], 0
    while len(out) < n:
        scene = _random_scene(rng)
        t, b = rng.choice(len(scene), size=2, replace=False)
        action = ACTIONS[int(rng.integers(len(ACTIONS)))]
        try:
            ins = generate_instruction(scene, scene[t].id, scene[b].id, action, rng, split=split)
        except NoUniqueReferenceError as exc:
            failures += 1
            assert exc.block_id in (scene[t].id, scene[b].id)
            assert referring_expressions(scene, exc.block_id) == []
            continue
        out.append((scene, ins))
    return out, failures


@pytest.fixture(scope="module")
def train_samples():
    return _sample(1500, 1, "train")


@pytest.fixture(scope="module")
def held_out_samples():
    return _sample(600, 2, "held_out")


# --- determinism ----------------------------------------------------------------------------------


def test_same_seed_same_output_different_seed_differs():
    scene = [SceneBlock(0, "cube", "red", (0, 0, 0.5)), SceneBlock(1, "cube", "red", (0.08, 0, 0.5)),
             SceneBlock(2, "peg", "blue", (0.04, 0, 0.7)), SceneBlock(3, "hole_block", "green", (-0.1, 0, 0.6))]

    def run(seed: int) -> list[Instruction]:
        rng = np.random.default_rng(seed)
        return [generate_instruction(scene, i % 2, 2 + i % 2, ACTIONS[i % 7], rng) for i in range(30)]

    assert run(7) == run(7)
    assert [i.text for i in run(7)] != [i.text for i in run(8)]
    assert _sample(50, 3, "train")[0] == _sample(50, 3, "train")[0]


# --- spans and uniqueness over random scenes ------------------------------------------------------


@pytest.mark.parametrize("which", ["train", "held_out"])
def test_spans_exact_and_expressions_unique(which, train_samples, held_out_samples):
    samples, _ = train_samples if which == "train" else held_out_samples
    for scene, ins in samples:
        (ts, te), (bs, be) = ins.target_span, ins.base_span
        assert 0 <= ts < te <= len(ins.text) and 0 <= bs < be <= len(ins.text)
        assert te <= bs or be <= ts, "spans overlap"
        for (s, e), expr, block_id in ((ins.target_span, ins.target_expression, ins.target_id),
                                       (ins.base_span, ins.base_expression, ins.base_id)):
            phrase = ins.text[s:e]
            assert phrase.startswith(("the ", "The "))
            assert s == 0 or ins.text[s - 1] == " "
            assert e == len(ins.text) or not ins.text[e].isalnum()
            # the span text means exactly the recorded structure ...
            assert parse_expression(phrase) == expr, (ins.text, phrase)
            # ... which denotes exactly this block, by the library and by an independent evaluation
            assert resolve(expr, scene) == [block_id]
            assert denotes_uniquely(expr, scene, block_id)
            assert _brute_denotes(expr, scene) == [block_id]
            if expr.relation is not None:
                a = scene[[b.id for b in scene].index(resolve(expr.relation.anchor, scene)[0])]
                me = scene[[b.id for b in scene].index(block_id)]
                axis, sign = {"left": (0, -1), "right": (0, 1), "front": (2, -1), "behind": (2, 1)}[
                    expr.relation.kind]
                assert sign * (me.position_cam[axis] - a.position_cam[axis]) > M
        assert ins.text[ts:te] == ins.target_phrase and ins.text[bs:be] == ins.base_phrase


def test_identical_duplicates_covered_and_failures_justified(train_samples):
    # _sample already checks that every NoUniqueReferenceError had no valid expression at all
    samples, failures = train_samples
    assert failures > 0
    with_duplicates = [ins for scene, ins in samples
                       if any((a.type, a.color) == (b.type, b.color) for i, a in enumerate(scene) for b in scene[i + 1:])]
    assert len(with_duplicates) > 300
    assert sum(i.target_expression.relation is not None or i.base_expression.relation is not None
               for i in with_duplicates) > 150


def test_failures_rare_in_varied_scenes():
    rng = np.random.default_rng(4)
    total = failed = 0
    for _ in range(300):
        n = int(rng.integers(2, 9))
        scene = [SceneBlock(i, str(rng.choice(BLOCK_TYPES)), str(rng.choice(list(COLORS))),
                            (rng.uniform(-0.2, 0.2), 0.1, rng.uniform(0.4, 0.8))) for i in range(n)]
        for b in scene:
            total += 1
            failed += referring_expressions(scene, b.id) == []
    assert failed < 0.06 * total


def test_relations_and_attribute_expressions_both_occur(train_samples):
    exprs = [e for _, ins in train_samples[0] for e in (ins.target_expression, ins.base_expression)]
    kinds = {e.relation.kind for e in exprs if e.relation is not None}
    assert kinds == {"left", "right", "front", "behind"}
    assert any(e.relation is None and e.color is None for e in exprs)  # "the cube"
    assert any(e.relation is None and e.type is None and e.color for e in exprs)  # "the red block"
    assert any(e.relation is None and e.type and e.color for e in exprs)  # "the red cube"


def test_simplest_expression_preferred():
    scene = [SceneBlock(0, "cube", "red", (0, 0, 0.5)), SceneBlock(1, "bar", "blue", (0.1, 0, 0.5)),
             SceneBlock(2, "peg", "green", (-0.1, 0, 0.6))]
    rng = np.random.default_rng(0)
    exprs = [generate_instruction(scene, 0, 1, "stack", rng).target_expression for _ in range(300)]
    simple = sum(e.relation is None and (e.type is None) != (e.color is None) for e in exprs)
    assert simple > 0.6 * len(exprs)
    assert not any(e.relation is not None and e.type is not None for e in exprs)  # degenerate head


# --- coverage and splits --------------------------------------------------------------------------


def test_all_actions_templates_and_phrasings_appear(train_samples, held_out_samples):
    train = [ins for _, ins in train_samples[0]]
    held = [ins for _, ins in held_out_samples[0]]
    assert {i.action for i in train} == set(ACTIONS) == {i.action for i in held}
    assert {i.template_id for i in train} == set(TEMPLATE_SPLITS["train"])
    assert {i.template_id for i in held} == set(TEMPLATE_SPLITS["held_out"])
    assert {i.phrasing for i in train} == {p for p in PHRASES if not p.held_out}
    assert {i.phrasing for i in held} == {p for p in PHRASES if p.held_out}


def test_held_out_material_never_in_train(train_samples, held_out_samples):
    for _, ins in train_samples[0]:
        assert ins.split == "train"
        assert ins.template_id not in TEMPLATE_SPLITS["held_out"]
        assert not get_template(ins.template_id).held_out and not ins.phrasing.held_out
        assert " that is " not in ins.target_phrase and " that is " not in ins.base_phrase
    held = [ins for _, ins in held_out_samples[0]]
    assert all(i.split == "held_out" and i.phrasing.held_out for i in held)
    assert any(" that is " in i.target_phrase or " that is " in i.base_phrase for i in held)


def test_template_splits_and_counts():
    assert len(TEMPLATE_SPLITS["train"]) >= 6 and len(TEMPLATE_SPLITS["held_out"]) >= 2
    assert not set(TEMPLATE_SPLITS["train"]) & set(TEMPLATE_SPLITS["held_out"])
    assert {t.id for t in TEMPLATES} == (set(TEMPLATE_SPLITS["train"]) | set(TEMPLATE_SPLITS["held_out"])
                                         | set(TEMPLATE_SPLITS["novel"]))
    for action in ACTIONS:
        assert len(phrasings(action)) >= 4 and len(phrasings(action, held_out=True)) >= 2


def test_explicit_template_id():
    scene = [SceneBlock(0, "peg", "red", (0, 0, 0.5)), SceneBlock(1, "hole_block", "blue", (0.1, 0, 0.5))]
    rng = np.random.default_rng(0)
    ins = generate_instruction(scene, 0, 1, "insert", rng, template_id="base_first")
    assert ins.template_id == "base_first"
    assert ins.text.lower().startswith(ins.base_phrase.lower() + " is the base: ")
    ins = generate_instruction(scene, 0, 1, "insert", rng, split="held_out", template_id="verb_obj_prep_obj")
    assert ins.split == "held_out" and ins.phrasing.held_out


def test_fill_spans():
    text, s1, s2 = fill(get_template("prep_first"), verb="put", prep="behind", obj1="the cube", obj2="the bar")
    assert text == "behind the bar, put the cube"
    assert text[s1[0]:s1[1]] == "the cube" and text[s2[0]:s2[1]] == "the bar"


# --- phrasings ------------------------------------------------------------------------------------


def test_phrase_to_action_every_phrasing():
    for p in PHRASES:
        assert phrase_to_action(p.verb, p.prep) == p.action
        assert phrase_to_action(p.verb.upper(), "  " + p.prep + " ") == p.action
    assert phrase_to_action("put", "upon") == "stack"
    assert phrase_to_action("slide", "into") == "combine"
    assert phrase_to_action("put", "behind") == "back"
    with pytest.raises(UnknownPhraseError):
        phrase_to_action("eat", "into")


def test_match_action_on_generated_text(train_samples, held_out_samples):
    n_checked = 0
    for _, ins in train_samples[0] + held_out_samples[0]:
        no_relations = ins.target_expression.relation is None and ins.base_expression.relation is None
        pronoun = re.search(rf"\b{ins.phrasing.verb} it {ins.phrasing.prep}\b", ins.text.lower())
        if no_relations or pronoun:
            assert match_action(ins.text).action == ins.action, ins.text
            n_checked += 1
    assert n_checked > 1000
    with pytest.raises(UnknownPhraseError):
        match_action("wave at the red cube")


# --- referring expressions on hand-made scenes ----------------------------------------------------


def test_resolve_relations_in_camera_frame():
    scene = [SceneBlock(1, "cube", "red", (-0.05, 0.1, 0.50)),
             SceneBlock(2, "cube", "red", (0.05, 0.1, 0.50)),
             SceneBlock(3, "cylinder", "red", (0.00, 0.1, 0.60)),
             SceneBlock(4, "peg", "green", (0.00, 0.1, 0.40))]
    cyl = RefExp("cylinder", "red")
    assert resolve(RefExp("cube"), scene) == [1, 2]
    assert resolve(RefExp("cube", relation=Relation("left", cyl)), scene) == [1]
    assert resolve(RefExp("cube", relation=Relation("right", cyl)), scene) == [2]
    assert resolve(RefExp(relation=Relation("front", cyl)), scene) == [1, 2, 4]  # closer to camera
    assert resolve(RefExp(relation=Relation("behind", RefExp("peg"))), scene) == [1, 2, 3]
    assert resolve(RefExp("cube", relation=Relation("left", RefExp("cube"))), scene) == []  # anchor ambiguous
    assert resolve(RefExp(color="red"), scene) == [1, 2, 3]
    rng = np.random.default_rng(0)
    texts = {render(RefExp("cube", relation=Relation("left", cyl)), rng) for _ in range(50)}
    assert texts <= {f"the {n} left of the {c} {m}" for n in ("cube", "square block", "box")
                     for c in ("red", "crimson") for m in ("cylinder", "round block", "drum")}
    assert "the cube left of the red cylinder" in texts


def test_borderline_relation_not_used():
    # cube 1 is only 10 mm left of the bar: "the cube left of the bar" would be borderline
    scene = [SceneBlock(0, "bar", "blue", (0.0, 0, 0.5)), SceneBlock(1, "cube", "red", (-0.010, 0, 0.5)),
             SceneBlock(2, "cube", "red", (0.05, 0, 0.5))]
    assert referring_expressions(scene, 1) == []
    assert all(e.relation.kind == "right" for e in referring_expressions(scene, 2) if e.relation)
    # a distractor 10 mm right of the bar makes "right of the bar" unusable for cube 2 too
    scene[1] = SceneBlock(1, "cube", "red", (0.010, 0, 0.5))
    assert referring_expressions(scene, 2) == []
    with pytest.raises(NoUniqueReferenceError):
        generate_instruction(scene, 2, 0, "front", np.random.default_rng(0))


def test_relations_name_only_the_anchors_allowed():
    """Two red cubes, told apart only by a relation to the bar or to the peg: with the bar out
    of the picture (not among ``anchors``) every expression for a cube anchors on the peg; with
    neither allowed, no expression exists; uniqueness is still over every block."""
    scene = [SceneBlock(0, "bar", "blue", (0.0, 0, 0.5)), SceneBlock(1, "cube", "red", (-0.05, 0, 0.5)),
             SceneBlock(2, "cube", "red", (0.05, 0, 0.5)), SceneBlock(3, "peg", "green", (0.0, 0, 0.4))]
    def anchor_ids(exprs):
        return {resolve(e.relation.anchor, scene)[0] for e in exprs}

    assert anchor_ids(referring_expressions(scene, 1)) == {0, 3}
    assert anchor_ids(referring_expressions(scene, 1, anchors={1, 2, 3})) == {3}
    assert referring_expressions(scene, 1, anchors={1, 2}) == []
    rng = np.random.default_rng(0)
    for _ in range(20):
        ins = generate_instruction(scene, 1, 3, "front", rng, anchors={1, 2, 3})
        assert resolve(ins.target_expression.relation.anchor, scene) == [3]
    with pytest.raises(NoUniqueReferenceError):
        generate_instruction(scene, 1, 3, "front", rng, anchors={1, 2})


def test_identical_blocks_side_by_side_raise():
    scene = [SceneBlock(0, "cube", "red", (0.0, 0, 0.5)), SceneBlock(1, "cube", "red", (0.045, 0, 0.5))]
    with pytest.raises(NoUniqueReferenceError) as info:
        generate_instruction(scene, 0, 1, "stack", np.random.default_rng(0))
    assert isinstance(info.value, InstructionError) and info.value.block_id == 0


def test_parse_expression_forms():
    assert parse_expression("The crimson block with the hole") == RefExp("hole_block", "red")
    assert parse_expression("the cube that is red") == RefExp("cube", "red")
    assert parse_expression("the object behind the navy peg") == RefExp(
        relation=Relation("behind", RefExp("peg", "blue")))
    assert parse_expression("the red cube that is in front of the bar") == RefExp(
        "cube", "red", Relation("front", RefExp("bar")))
    with pytest.raises(UnknownPhraseError):
        parse_expression("a red cube")
    with pytest.raises(UnknownPhraseError):
        parse_expression("the red sphere")


# --- typed errors ---------------------------------------------------------------------------------


def _two() -> list[SceneBlock]:
    return [SceneBlock(0, "peg", "red", (0, 0, 0.5)), SceneBlock(1, "hole_block", "blue", (0.1, 0, 0.5))]


def test_scene_block_errors():
    with pytest.raises(UnknownBlockError):
        SceneBlock(0, "sphere", "red", (0, 0, 0.5))
    with pytest.raises(UnknownColorError):
        SceneBlock(0, "cube", "pink", (0, 0, 0.5))
    for bad in [(0, 0), (0, 0, float("nan")), "abc", None]:
        with pytest.raises(ValidationError):
            SceneBlock(0, "cube", "red", bad)
    for bad_id in ["0", 1.5, True]:
        with pytest.raises(ValidationError):
            SceneBlock(bad_id, "cube", "red", (0, 0, 0.5))
    b = SceneBlock(np.int64(3), "cube", "red", np.array([0.0, 0.1, 0.5]))
    assert b.id == 3 and type(b.id) is int and b.position_cam == (0.0, 0.1, 0.5)
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.color = "blue"  # type: ignore[misc]


def test_generate_instruction_errors():
    rng = np.random.default_rng(0)
    scene = _two()
    with pytest.raises(UnknownActionError) as info:
        generate_instruction(scene, 0, 1, "throw", rng)
    assert isinstance(info.value, ValidationError) and info.value.field == "action"
    with pytest.raises(BlockNotInSceneError):
        generate_instruction(scene, 7, 1, "insert", rng)
    with pytest.raises(BlockNotInSceneError):
        generate_instruction(scene, 0, 9, "insert", rng)
    with pytest.raises(SameBlockError):
        generate_instruction(scene, 0, 0, "insert", rng)
    with pytest.raises(DuplicateBlockIdError):
        generate_instruction(scene + [SceneBlock(1, "cube", "red", (0, 0, 0.7))], 0, 1, "insert", rng)
    with pytest.raises(UnknownTemplateError):
        generate_instruction(scene, 0, 1, "insert", rng, template_id="nope")
    with pytest.raises(TemplateSplitError):
        generate_instruction(scene, 0, 1, "insert", rng, template_id=TEMPLATE_SPLITS["held_out"][0])
    with pytest.raises(UnknownSplitError):
        generate_instruction(scene, 0, 1, "insert", rng, split="test")
    with pytest.raises(ValidationError):
        generate_instruction([("cube", "red")], 0, 1, "insert", rng)  # type: ignore[list-item]
    with pytest.raises(UnknownActionError):
        phrasings("throw")
    with pytest.raises(BlockNotInSceneError):
        referring_expressions(scene, 5)
    with pytest.raises(UnknownBlockError):
        RefExp("sphere")
    with pytest.raises(UnknownColorError):
        RefExp(color="pink")
    with pytest.raises(ValidationError):
        Relation("above", RefExp("cube"))
    with pytest.raises(ValidationError):
        Relation("left", RefExp("cube", relation=Relation("left", RefExp("bar"))))


# --- the "novel" template split -------------------------------------------------------------------


@pytest.fixture(scope="module")
def novel_samples():
    return _sample(600, 4, "novel")


def _digest(samples: list[tuple[list[SceneBlock], Instruction]]) -> str:
    rows = [[i.text, list(i.target_span), list(i.base_span), i.template_id, i.phrasing.verb] for _, i in samples]
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()


_SCENE4 = [SceneBlock(0, "cube", "red", (0, 0, 0.5)), SceneBlock(1, "cube", "red", (0.08, 0, 0.5)),
           SceneBlock(2, "peg", "blue", (0.04, 0, 0.7)), SceneBlock(3, "hole_block", "green", (-0.1, 0, 0.6))]

# Generated before the "novel" split existed (same seeds): train and held_out must not change.
_TRAIN_2024 = [
    "Grab the box left of the stick and plug it into the block behind the socket",
    "Join the object right of the blue piece with the green block!",
    "I want you to set the red block left of the stick on the rod",
    "find the green block, then attach the red cube right of the peg to the front of it",
    "Pick up the crimson object left of the peg, then attach it to the right side of the blue block!",
    "find the green block, then put the block right of the blue object to the left of it",
    "place the crimson block left of the navy object behind the rod.",
    "grab the box right of the blue object and plug it into the green object",
    "join the red block left of the peg with the blue pin.",
    "Place the crimson piece right of the blue object on top of the block with the hole",
    "pick up the red cube left of the peg, then place it in front of the navy object",
    "Grab the crimson cube right of the blue object and assemble it to the right of the block with a hole.",
    "grab the crimson piece left of the blue block and place it to the left of the stick",
    "the block with the hole is the base: put the crimson square block right of the stick behind it.",
]
_HELD_OUT_2024 = [
    "Could you please lower the box left of the stick into the block that is blue?",
    "could you please connect the red block that is right of the blue object with the green holed block?",
    "On the stick, pile the red box left of the stick",
    "with the block right of the blue object in hand, position it in front of the holed block that is green.",
    "To the right of the stick, position the cube left of the navy piece.",
    "Could you please position the object that is right of the navy object to the left of the block with a hole?",
    "behind the object that is behind the block with the hole, position the red object that is left of the navy "
    "object.",
    "could you please drop the red square block that is right of the peg into the holed block that is green?",
    "With the peg, connect the crimson box that is left of the pin",
    "Could you please rest the red block that is right of the peg on top of the green block?",
    "could you please move the crimson square block that is left of the rod to the front of the pin?",
    "Could you please position the crimson piece that is right of the blue block to the right of the block with "
    "the hole?",
    "with the crimson square block left of the stick in hand, position it to the left of the rod.",
    "behind the block with the hole, position the crimson piece that is right of the blue piece",
]


def test_train_and_held_out_output_unchanged_for_fixed_seeds():
    for split, expected in (("train", _TRAIN_2024), ("held_out", _HELD_OUT_2024)):
        rng = np.random.default_rng(2024)
        got = [generate_instruction(_SCENE4, i % 2, 2 + i % 2, ACTIONS[i % 7], rng, split=split).text
               for i in range(14)]
        assert got == expected, split
    assert _digest(_sample(400, 11, "train")[0]) == \
        "752ed0ec383ba0365d775d556fbed320c78ea851dd7a6526bd545184f9979704"
    assert _digest(_sample(400, 12, "held_out")[0]) == \
        "0cc76f949d612b800be9d475b5ac5d28aeddbfc28538994539f7695cf58d5d00"


def test_novel_templates_are_new_frames():
    novel = [t for t in TEMPLATES if t.split == "novel"]
    assert SPLITS == ("train", "held_out", "novel")
    assert 6 <= len(novel) <= 8 and tuple(t.id for t in novel) == TEMPLATE_SPLITS["novel"]
    seen = [t for t in TEMPLATES if t.split != "novel"]
    assert not {t.id for t in novel} & {t.id for t in seen}
    # a frame is its literal text with the slots blanked: none of the novel frames is an old one
    def frame(t: Template) -> tuple[str, ...]:
        return tuple(lit.strip(" ,;:?").lower() for lit, _f, _s, _c in string.Formatter().parse(t.pattern))
    assert not {frame(t) for t in novel} & {frame(t) for t in seen}
    for t in novel:
        fields = [f for _lit, f, _s, _c in string.Formatter().parse(t.pattern) if f is not None]
        assert sorted(fields) == ["obj1", "obj2", "prep", "verb"], t.id
        assert t.held_out  # kept out of training
    # no literal word of a novel frame is an action verb or preposition (match_action stays reliable)
    words = {w for p in PHRASES for w in (p.verb, p.prep)}
    for t in novel:
        literal = " ".join(lit for lit, _f, _s, _c in string.Formatter().parse(t.pattern)).lower()
        assert not any(re.search(rf"\b{re.escape(w)}\b", literal) for w in words), t.id


def test_template_split_field_backwards_compatible():
    assert Template("a", "{verb} {obj1} {prep} {obj2}").split == "train"
    old = Template("a", "{verb} {obj1} {prep} {obj2}", held_out=True)
    assert old.split == "held_out" and old == Template("a", "{verb} {obj1} {prep} {obj2}", split="held_out")
    assert Template("a", "{verb} {obj1} {prep} {obj2}", split="novel").held_out
    assert not Template("a", "{verb} {obj1} {prep} {obj2}", split="train").held_out
    with pytest.raises(ValidationError):
        Template("a", "{verb} {obj1} {prep} {obj2}", held_out=True, split="train")
    with pytest.raises(UnknownSplitError):
        Template("a", "{verb} {obj1} {prep} {obj2}", split="test")
    assert [t.id for t in TEMPLATES if not t.held_out] == list(TEMPLATE_SPLITS["train"])
    assert all(get_template(i).split == s for s in SPLITS for i in TEMPLATE_SPLITS[s])


def test_novel_templates_never_in_train_or_held_out(train_samples, held_out_samples, novel_samples):
    novel_ids = set(TEMPLATE_SPLITS["novel"])
    for _, ins in train_samples[0] + held_out_samples[0]:
        assert ins.template_id not in novel_ids
        assert get_template(ins.template_id).split == ins.split
    for split, seed in (("train", 21), ("held_out", 22)):
        assert not {i.template_id for _, i in _sample(300, seed, split)[0]} & novel_ids


def test_novel_split_uses_novel_templates_and_held_out_phrasings(novel_samples):
    samples = [ins for _, ins in novel_samples[0]]
    assert {i.template_id for i in samples} == set(TEMPLATE_SPLITS["novel"])
    assert all(i.split == "novel" and get_template(i.template_id).split == "novel" for i in samples)
    assert {i.phrasing for i in samples} == {p for p in PHRASES if p.held_out}
    assert {i.action for i in samples} == set(ACTIONS)
    assert any(" that is " in i.target_phrase or " that is " in i.base_phrase for i in samples)
    n_checked = 0
    for scene, ins in novel_samples[0]:
        (ts, te), (bs, be) = ins.target_span, ins.base_span
        assert te <= bs or be <= ts, "spans overlap"
        for (s, e), expr, block_id in ((ins.target_span, ins.target_expression, ins.target_id),
                                       (ins.base_span, ins.base_expression, ins.base_id)):
            phrase = ins.text[s:e]
            assert phrase.startswith(("the ", "The ")) and (s == 0 or ins.text[s - 1] == " ")
            assert parse_expression(phrase) == expr
            assert resolve(expr, scene) == [block_id]
        no_relations = ins.target_expression.relation is None and ins.base_expression.relation is None
        pronoun = re.search(rf"\b{ins.phrasing.verb} it {ins.phrasing.prep}\b", ins.text.lower())
        if no_relations or pronoun:
            assert match_action(ins.text).action == ins.action, ins.text
            n_checked += 1
    assert n_checked > 300


def test_novel_split_is_deterministic_and_differs_from_held_out_only_in_templates():
    def run(split: str, template_id: str | None = None) -> list[Instruction]:
        rng = np.random.default_rng(99)
        return [generate_instruction(_SCENE4, i % 2, 2 + i % 2, ACTIONS[i % 7], rng, split=split,
                                     template_id=template_id) for i in range(40)]

    novel = run("novel")
    assert novel == run("novel") and {i.template_id for i in novel} <= set(TEMPLATE_SPLITS["novel"])
    # with the template fixed, "novel" draws exactly what "held_out" draws (phrasings, expressions, text)
    for template_id in TEMPLATE_SPLITS["novel"]:
        held = run("held_out", template_id)
        assert run("novel", template_id) == [dataclasses.replace(i, split="novel") for i in held]


def test_explicit_novel_template_id():
    scene = [SceneBlock(0, "peg", "red", (0, 0, 0.5)), SceneBlock(1, "hole_block", "blue", (0.1, 0, 0.5))]
    rng = np.random.default_rng(0)
    with pytest.raises(TemplateSplitError):
        generate_instruction(scene, 0, 1, "insert", rng, template_id="keeping_base_still")
    ins = generate_instruction(scene, 0, 1, "insert", rng, split="novel", template_id="keeping_base_still")
    assert ins.template_id == "keeping_base_still" and ins.phrasing.held_out
    assert ins.text.lower().startswith("keeping " + ins.base_phrase.lower() + " still, ")
    assert ins.text.rstrip(".!").endswith(f"{ins.phrasing.prep} it")
    ins = generate_instruction(scene, 0, 1, "insert", rng, split="novel", template_id="could_you_please")
    assert ins.split == "novel" and ins.template_id == "could_you_please"
    text, s1, s2 = fill(get_template("why_dont_you"), verb="drop", prep="into", obj1="the peg", obj2="the socket")
    assert text == "why don't you drop the peg into the socket?"
    assert text[s1[0]:s1[1]] == "the peg" and text[s2[0]:s2[1]] == "the socket"
    with pytest.raises(UnknownSplitError) as info:
        generate_instruction(scene, 0, 1, "insert", rng, split="unseen")
    assert "novel" in str(info.value)


def test_language_split_novel_in_datagen_config_and_clis(tmp_path, monkeypatch):
    from cell.plugins.hardware.pybullet import datagen_cmd
    from cell.core.cli.main import build_parser, main
    from cell.plugins.hardware.pybullet.datagen import generator
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig

    assert DatagenConfig(language_split="novel").language_split == "novel"
    assert DatagenConfig.from_dict(DatagenConfig(language_split="novel").to_dict()).language_split == "novel"
    for bad in ("unseen", "Novel", ""):
        with pytest.raises(ValidationError) as info:
            DatagenConfig(language_split=bad)
        assert info.value.field == "language_split" and "'novel'" in str(info.value)
    assert datagen_cmd.LANGUAGE_SPLITS == SPLITS
    from cell.core.discovery import CellPlugins
    sim = CellPlugins()
    sim.load(["pybullet"])  # `cell datagen` and `cell scene` are the pybullet plugin's commands
    parser = build_parser(sim)
    assert parser.parse_args(["datagen", "--out", "x", "--language-split", "novel"]).language_split == "novel"
    assert parser.parse_args(["scene", "--seed", "1", "--out", "x", "--split", "novel"]).split == "novel"

    seen = {}

    def fake_generate_dataset(out, **kw):  # type: ignore[no-untyped-def]
        seen.update(kw)
        return SimpleNamespace(root=out, split=kw["split"], images=kw["images"], rendered=0, skipped_shards=0,
                               seconds=0.0, images_per_s=0.0, counts={})

    monkeypatch.setattr(generator, "generate_dataset", fake_generate_dataset)
    assert main(["datagen", "--out", str(tmp_path / "d"), "--images", "3", "--split", "val",
                 "--language-split", "novel", "--no-progress"]) == 0
    assert seen["config"].language_split == "novel" and seen["split"] == "val"

"""The mdetr grounder refuses a block type that is not in view: on rendered scenes (RGB-D), an
instruction whose base phrase names a type no block in the image has ("the green socket" with no
socket) is refused (NothingGrounded, or AmbiguousReference where two blocks remain), while the scene's own instruction is grounded."""

from __future__ import annotations

import pytest

from cell.core.blocks.vocabulary import BLOCK_TYPES, TYPE_NOUNS
from cell.core.data import Camera, CameraIntrinsics, Observation
from cell.core.errors import GroundingError, NothingGrounded


@pytest.fixture(scope="module")
def grounder():  # type: ignore[no-untyped-def]
    from cell.plugins.grounding.mdetr.config import MdetrConfig
    from cell.plugins.grounding.mdetr.grounder import MdetrGrounder
    g = MdetrGrounder(MdetrConfig(num_threads=2))
    g.setup()
    yield g
    g.close()


def test_a_type_not_in_view_is_refused_and_the_true_instruction_is_not(grounder):  # type: ignore[no-untyped-def]
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator
    gen = ImageGenerator(DatagenConfig())
    refused_absent, grounded_true, n = 0, 0, 0
    try:
        for i in range(8):
            s = gen.generate(23, i)
            obs = Observation(rgb=s.rgb, camera=Camera(CameraIntrinsics.from_K(s.K, s.rgb.shape[1], s.rgb.shape[0]),
                                                       s.T_world_cam), depth=s.depth)
            t = s.task
            base = next(x for x in s.instances if x.block_id == t.base_id)
            present = {x.type for x in s.instances}
            missing = [b for b in BLOCK_TYPES if b not in present]
            if not missing or t.base_span is None:
                continue
            a, b = t.base_span
            text = t.instruction[:a] + f"the {base.color} {TYPE_NOUNS[missing[i % len(missing)]][0]}" + t.instruction[b:]
            n += 1
            try:
                grounder.ground(obs, text)
            except NothingGrounded as exc:
                refused_absent += 1
                assert "no block in view" in str(exc)
            except GroundingError:  # refused as ambiguous: not executed either
                refused_absent += 1
            try:
                grounder.ground(obs, t.instruction)
                grounded_true += 1
            except GroundingError:
                pass
    finally:
        gen.close()
    assert n >= 5
    # without the type rule about 1 in 13 such instructions was refused (data/dev: 15 of 202)
    assert refused_absent >= n / 2, (refused_absent, n)
    # the shipped weights refuse 14 % of true instructions on val (model card): at most 2 of these 8
    assert grounded_true >= n - 2, (grounded_true, n)


def test_the_grounding_says_the_block_type_it_read(grounder):  # type: ignore[no-untyped-def]
    """Each grounded reference carries the type the reader read from the whole instruction, so
    the pose stage need not guess it from the phrase's noun: "the hole of the red box" is a block
    with a hole, though "box" alone would say a cube."""
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator
    gen = ImageGenerator(DatagenConfig())
    checked = 0
    try:
        for i in range(12):
            s = gen.generate(29, i)
            t = s.task
            if t.action != "insert" or t.base_span is None:
                continue
            obs = Observation(rgb=s.rgb, camera=Camera(CameraIntrinsics.from_K(s.K, s.rgb.shape[1], s.rgb.shape[0]),
                                                       s.T_world_cam), depth=s.depth)
            base = next(x for x in s.instances if x.block_id == t.base_id)
            target = next(x for x in s.instances if x.block_id == t.target_id)
            text = f"insert the {target.color} peg into the hole of the {base.color} box"
            try:
                g = grounder.ground(obs, text)
            except GroundingError:
                continue
            assert (g.target.block_type, g.base.block_type) == ("peg", "hole_block")
            assert g.base.phrase.endswith(f"the {base.color} box")
            checked += 1
    finally:
        gen.close()
    assert checked >= 1


def test_a_loose_noun_is_looked_for_by_the_rest_of_the_phrase(grounder):  # type: ignore[no-untyped-def]
    """"the green box" for a green block with a hole: the reader reads "box" as a cube, which
    is not in view; the noun is one people use for several types, so the block is found by its
    colour instead of refused. "the green cube" (a noun of one type) and "the box" (nothing but
    the loose noun) are never looked for again without their type."""
    from cell.core.data.grounding import box_iou
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator
    gen = ImageGenerator(DatagenConfig())
    right = retried = dropped = n = 0
    try:
        for seed in (31, 37, 41):
            for i in range(10):
                s = gen.generate(seed, i)
                t = s.task
                base = next(x for x in s.instances if x.block_id == t.base_id)
                same_colour = [x for x in s.instances if x.color == base.color and x.px_count_visib > 0]
                if t.base_span is None or base.type == "cube" or len(same_colour) != 1:
                    continue
                obs = Observation(rgb=s.rgb, camera=Camera(CameraIntrinsics.from_K(s.K, s.rgb.shape[1], s.rgb.shape[0]),
                                                           s.T_world_cam), depth=s.depth)
                a, b = t.base_span
                n += 1
                loose = t.instruction[:a] + f"the {base.color} box" + t.instruction[b:]
                try:
                    g = grounder.ground(obs, loose)
                    x, y, w, h = base.bbox_visib
                    right += int(box_iou(g.base.box_xyxy, (x, y, x + w, y + h)) >= 0.5)
                    dropped += int(g.base.block_type is None)  # found again without the guessed type
                except GroundingError:
                    pass
                try:
                    g = grounder.ground(obs, t.instruction[:a] + f"the {base.color} cube" + t.instruction[b:])
                    retried += int(g.base.block_type != "cube")
                except GroundingError:
                    pass
                try:  # a loose noun and nothing else: without its type it would be any block
                    g = grounder.ground(obs, t.instruction[:a] + "the box" + t.instruction[b:])
                    retried += int(g.base.block_type is None)
                except GroundingError:
                    pass
    finally:
        gen.close()
    assert n >= 6, n
    assert right >= 0.8 * n, (right, n)
    assert dropped >= 1 and retried == 0, (dropped, retried)


def test_which_nouns_are_loose() -> None:
    from cell.core.reader.loose import loose_noun
    from cell.core.reader.reader import ReadReference

    def ref(text: str, phrase: str, anchor: str | None = None) -> bool:
        i = text.index(phrase)
        span = None if anchor is None else (text.index(anchor, i), text.index(anchor, i) + len(anchor))
        r = ReadReference(span=(i, i + len(phrase)), color=None, type="cube", relation=None, anchor_color=None,
                          anchor_type=None, anchor_span=span, p_span=1.0)
        return loose_noun(r, text)

    assert ref("put the green box on the red cube", "the green box")
    assert ref("put the long flat slab on the red cube", "the long flat slab")
    assert ref("lay the purple plates down", "the purple plates")
    assert not ref("put the green box with the hole on the red cube", "the green box with the hole")
    assert not ref("put the red cube on the green box", "the red cube")
    assert not ref("put the grooved box on the green box", "the grooved box")
    # the anchor's noun is not the reference's
    assert not ref("put the cube left of the green box on it", "the cube left of the green box", "the green box")

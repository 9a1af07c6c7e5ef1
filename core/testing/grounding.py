"""Conformance suite for grounding stages."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from cell.core.data import Camera, GroundingResult, Observation
from cell.core.errors import AmbiguousReference, CellError, InstructionError, NothingGrounded
from cell.core.testing._util import fingerprint, iou, median_seconds
from cell.core.testing.base import StageConformance, call_typed
from cell.core.testing.scenes import SceneCase

METAMORPHIC_FLOOR = 0.5
"""Fraction of the compared scenes in which a metamorphic relation must hold (the suite's own
bar; nothing a plugin declares lowers it)."""


def exchange_phrases(text: str, span_a: tuple[int, int], span_b: tuple[int, int]) -> str:
    """``text`` with the phrases at the two character spans exchanged (sentence-initial
    capitals follow the position)."""
    (s1, e1), (s2, e2) = sorted([tuple(span_a), tuple(span_b)])
    first, second = text[s1:e1], text[s2:e2]

    def fit(phrase: str, at: int) -> str:
        starts = at == 0 or text[:at].rstrip()[-1:] in (".", "!", "?")
        return (phrase[:1].upper() if starts else phrase[:1].lower()) + phrase[1:]

    return text[:s1] + fit(second, s1) + text[e1:s2] + fit(first, s2) + text[e2:]


def repointed_instruction(case: SceneCase, seed: int = 0) -> tuple[str | None, int]:
    """(an instruction of the case's action naming a third well-visible block as the target,
    that block's id), or (None, -1) when no third block can be named uniquely."""
    from cell.core.language import NoUniqueReferenceError, generate_instruction

    t = case.task
    for bid in sorted(case.well_visible()):
        if bid in (t.target_id, t.base_id):
            continue
        try:
            ins = generate_instruction(case.blocks, bid, t.base_id, t.action, np.random.default_rng([case.seed, seed, bid]))
        except NoUniqueReferenceError:
            continue
        return ins.text, bid
    return None, -1


def rephrased_instruction(case: SceneCase, tries: int = 8) -> str | None:
    """Another generated phrasing of the case's task (different text), or None."""
    from cell.core.language import NoUniqueReferenceError, generate_instruction

    t = case.task
    for k in range(tries):
        try:
            ins = generate_instruction(case.blocks, t.target_id, t.base_id, t.action,
                                       np.random.default_rng([case.seed, 99, k]))
        except NoUniqueReferenceError:
            return None
        if ins.text.strip().lower() != t.instruction.strip().lower():
            return ins.text
    return None


def absent_instruction(case: SceneCase) -> str | None:
    """The case's instruction with the target phrase replaced by "the <colour> cube", a colour
    no block of the scene has, or None when every colour is present."""
    from cell.core.blocks.vocabulary import COLOR_SYNONYMS

    t = case.task
    if t.target_span is None:
        return None
    present = {b.color for b in case.blocks}
    absent = [c for c in COLOR_SYNONYMS if c not in present]
    if not absent:
        return None
    s, e = t.target_span
    phrase = f"the {COLOR_SYNONYMS[absent[0]][0]} cube"
    if t.instruction[s:s + 1].isupper():
        phrase = "T" + phrase[1:]
    return t.instruction[:s] + phrase + t.instruction[e:]


class GroundingConformance(StageConformance):
    """Checks for :class:`cell.core.stages.Grounder` implementations.

    ``min_iou``: the mean IoU of target and base boxes against ground truth on the rendered
    scenes; ``max_refusals``: how many of those scenes it may refuse with
    :class:`~cell.core.errors.NothingGrounded` or :class:`~cell.core.errors.AmbiguousReference`
    (a refusal scores IoU 0 in the accuracy check). An implementation may declare a higher bar,
    never a lower one: the suite's values are the floor.

    Metamorphic checks (the output must depend on the words): the target and base phrases
    exchanged → the boxes exchange; an instruction naming a third block → the target box moves
    onto it; another phrasing of the task → the same boxes; a phrase naming a colour no block
    has → a typed refusal; an empty instruction → :class:`~cell.core.errors.InstructionError`.
    Each holds in at least :data:`METAMORPHIC_FLOOR` of the scenes compared; the counts are
    recorded as properties. A :attr:`~cell.core.stages.Stage.privileged` stage (one answering
    from the simulator's truth) skips the checks that vary the words."""

    stage = "grounding"
    min_iou: ClassVar[float] = 0.5
    max_refusals: ClassVar[int] = 0

    def test_check_valid_result_on_scenes(self, stage_obj, scenes) -> None:
        refused = []
        for case in scenes.cases():
            try:
                res = stage_obj.ground(case.observation, case.task.instruction)
            except (NothingGrounded, AmbiguousReference) as e:
                refused.append(f"scene {case.seed}: {e}")
                continue
            assert isinstance(res, GroundingResult)
            assert res.image_size == (case.observation.width, case.observation.height)
            for role in ("target", "base"):
                x1, y1, x2, y2 = getattr(res, role).box_xyxy
                assert 0 <= x1 < x2 <= case.observation.width and 0 <= y1 < y2 <= case.observation.height
                assert 0.0 <= getattr(res, role).score <= 1.0
        allowed = min(self.max_refusals, GroundingConformance.max_refusals)  # a declaration only raises the bar
        assert len(refused) <= allowed, (f"{len(refused)} scenes refused (at most {allowed}; declared "
                                         f"{self.max_refusals}): " + "; ".join(refused))

    def test_check_accuracy(self, stage_obj, scenes, record_property) -> None:
        """Mean IoU of both boxes with the true ones over the scenes (a refusal counts 0), beside
        the same figure of the oracle and of the shipped grounder on the same scenes."""
        from cell.core.testing.reference import reference_figures

        def mean_iou(stage) -> float:  # type: ignore[no-untyped-def]
            ious = []
            for case in scenes.cases():
                try:
                    res = stage.ground(case.observation, case.task.instruction)
                except (NothingGrounded, AmbiguousReference):
                    ious += [0.0, 0.0]
                    continue
                ious += [iou(res.target.box_xyxy, case.grounding.target.box_xyxy),
                         iou(res.base.box_xyxy, case.grounding.base.box_xyxy)]
            return float(np.mean(ious))

        for k, v in reference_figures("grounding", stage_obj, scenes, mean_iou).items():
            record_property(k, v)
        value = mean_iou(stage_obj)
        bar = max(self.min_iou, GroundingConformance.min_iou)  # a declaration only raises the bar
        record_property("mean_iou", round(value, 4))
        record_property("bar", f"{bar} (declared {self.min_iou})")
        assert value >= bar, f"mean IoU {value:.3f} < {bar} (declared {self.min_iou})"

    def test_check_deterministic(self, stage_obj, scenes) -> None:
        if not self.deterministic:
            pytest.skip("declared non-deterministic")
        case = scenes.first()
        a = stage_obj.ground(case.observation, case.task.instruction)
        b = stage_obj.ground(case.observation, case.task.instruction)
        assert np.allclose(a.target.box_xyxy, b.target.box_xyxy) and np.allclose(a.base.box_xyxy, b.base.box_xyxy)

    def test_check_inputs_not_mutated(self, stage_obj, scenes) -> None:
        case = scenes.first()
        before = fingerprint(case.observation)
        text = str(case.task.instruction)
        stage_obj.ground(case.observation, text)
        assert fingerprint(case.observation) == before and text == case.task.instruction

    def test_check_empty_instruction_typed_error(self, stage_obj, scenes) -> None:
        case = scenes.first()
        for text in ("", "   "):
            res, err = call_typed(lambda: stage_obj.ground(case.observation, text))
            assert isinstance(err, InstructionError), (
                f"an empty instruction ({text!r}) must be refused with InstructionError, got "
                + (f"{type(err).__name__}" if err is not None else "a grounding"))

    # -- metamorphic checks: the output follows the words ------------------------------------
    def _ground(self, stage_obj, case, text: str) -> GroundingResult | None:  # type: ignore[no-untyped-def]
        res, err = call_typed(lambda: stage_obj.ground(case.observation, text))
        return res

    def _language_checks_apply(self, stage_obj) -> None:  # type: ignore[no-untyped-def]
        if getattr(stage_obj, "privileged", False):
            pytest.skip("privileged stage: it grounds the simulator's task, not the words")

    def test_check_roles_follow_the_words(self, stage_obj, scenes, record_property) -> None:
        """The target and base phrases exchanged in the instruction → the boxes exchange."""
        self._language_checks_apply(stage_obj)
        compared, swapped = 0, 0
        for case in scenes.cases():
            t = case.task
            if t.target_span is None or t.base_span is None:
                continue
            a = self._ground(stage_obj, case, t.instruction)
            b = self._ground(stage_obj, case, exchange_phrases(t.instruction, t.target_span, t.base_span))
            if a is None or b is None:
                continue
            compared += 1
            swapped += int(iou(b.target.box_xyxy, a.base.box_xyxy) >= 0.5
                           and iou(b.base.box_xyxy, a.target.box_xyxy) >= 0.5)
        record_property("roles_exchanged", f"{swapped}/{compared}")
        assert compared, "no scene was grounded both ways: the check cannot tell whether the words decide the roles"
        assert swapped / compared >= METAMORPHIC_FLOOR, (
            f"with target and base phrases exchanged, the boxes exchanged in {swapped} of {compared} scenes")

    def test_check_target_follows_a_new_referent(self, stage_obj, scenes, record_property) -> None:
        """An instruction naming a third block as the target → the target box moves onto it."""
        self._language_checks_apply(stage_obj)
        tried, found = 0, 0
        for case in scenes.cases():
            text, bid = repointed_instruction(case)
            if text is None:
                continue
            tried += 1
            res = self._ground(stage_obj, case, text)
            found += int(res is not None and iou(res.target.box_xyxy, case.boxes[bid]) >= 0.5)
        record_property("new_target_found", f"{found}/{tried}")
        if not tried:
            pytest.skip("no scene has a third well-visible block that an instruction can name uniquely")
        assert found / tried >= METAMORPHIC_FLOOR, (
            f"an instruction re-pointed to a third block moved the target box onto it in {found} of {tried} scenes")

    def test_check_same_task_other_words(self, stage_obj, scenes, record_property) -> None:
        """Another phrasing of the same task (other template, verb and descriptions) → the same boxes."""
        self._language_checks_apply(stage_obj)
        compared, same = 0, 0
        for case in scenes.cases():
            other = rephrased_instruction(case)
            if other is None:
                continue
            a = self._ground(stage_obj, case, case.task.instruction)
            b = self._ground(stage_obj, case, other)
            if a is None or b is None:
                continue
            compared += 1
            same += int(iou(a.target.box_xyxy, b.target.box_xyxy) >= 0.5 and iou(a.base.box_xyxy, b.base.box_xyxy) >= 0.5)
        record_property("rephrased_same", f"{same}/{compared}")
        assert compared, "no scene was grounded in both phrasings"
        assert same / compared >= METAMORPHIC_FLOOR, f"two phrasings of one task gave the same boxes in {same} of {compared} scenes"

    def test_check_absent_referent_refused(self, stage_obj, scenes, record_property) -> None:
        """A target phrase naming a colour no block in the scene has → a typed refusal."""
        self._language_checks_apply(stage_obj)
        n, refused = 0, 0
        for case in scenes.cases():
            text = absent_instruction(case)
            if text is None:
                continue
            n += 1
            res, err = call_typed(lambda: stage_obj.ground(case.observation, text))
            refused += int(isinstance(err, (NothingGrounded, AmbiguousReference)))
        record_property("absent_refused", f"{refused}/{n}")
        assert n and refused / n >= METAMORPHIC_FLOOR, (
            f"an absent referent was refused (NothingGrounded) in {refused} of {n} scenes")

    def test_check_odd_image_typed(self, stage_obj, scenes) -> None:
        case = scenes.first()
        small = case.observation.rgb[::2, ::2]
        K = case.observation.camera.intrinsics
        from cell.core.data import CameraIntrinsics
        intr = CameraIntrinsics(K.fx / 2, K.fy / 2, K.cx / 2, K.cy / 2, small.shape[1], small.shape[0])
        obs = Observation(np.ascontiguousarray(small), Camera(intr, case.observation.camera.T_world_cam))
        res, err = call_typed(lambda: stage_obj.ground(obs, case.task.instruction))
        if res is not None:
            assert res.image_size == (obs.width, obs.height), "boxes must refer to the image that was given"

    def test_check_latency(self, stage_obj, scenes, record_property) -> None:
        case = scenes.first()
        s = median_seconds(lambda: stage_obj.ground(case.observation, case.task.instruction))
        record_property("latency_ms", round(s * 1000, 2))
        assert s < 30.0


__all__ = ["GroundingConformance", "CellError"]

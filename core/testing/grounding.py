"""Conformance suite for grounding stages."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from cell.core.data import Camera, GroundingResult, Observation
from cell.core.errors import AmbiguousReference, CellError, NothingGrounded
from cell.core.testing._util import fingerprint, iou, median_seconds
from cell.core.testing.base import StageConformance, call_typed


class GroundingConformance(StageConformance):
    """Checks for :class:`cell.core.stages.Grounder` implementations.

    ``min_iou``: the mean IoU of target and base boxes against ground truth the
    implementation promises on the rendered scenes (declare your own); ``max_refusals``: how
    many of those scenes it may refuse with :class:`~cell.core.errors.NothingGrounded` or
    :class:`~cell.core.errors.AmbiguousReference` (a refusal scores IoU 0 in the accuracy check)."""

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
        assert len(refused) <= self.max_refusals, (f"{len(refused)} scenes refused (declared at most "
                                                   f"{self.max_refusals}): " + "; ".join(refused))

    def test_check_accuracy(self, stage_obj, scenes, record_property) -> None:
        ious = []
        for case in scenes.cases():
            try:
                res = stage_obj.ground(case.observation, case.task.instruction)
            except (NothingGrounded, AmbiguousReference):
                ious += [0.0, 0.0]
                continue
            ious += [iou(res.target.box_xyxy, case.grounding.target.box_xyxy),
                     iou(res.base.box_xyxy, case.grounding.base.box_xyxy)]
        record_property("mean_iou", float(np.mean(ious)))
        assert np.mean(ious) >= self.min_iou, f"mean IoU {np.mean(ious):.3f} < declared {self.min_iou}"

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
        res, err = call_typed(lambda: stage_obj.ground(case.observation, ""))
        assert err is not None or isinstance(res, GroundingResult)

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

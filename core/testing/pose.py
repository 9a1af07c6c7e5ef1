"""Conformance suite for pose stages."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from cell.core.blocks.catalog import get_block
from cell.core.data import GroundedPhrase, GroundingResult, PoseResult
from cell.core.testing._util import add_s, fingerprint, median_seconds
from cell.core.testing.base import StageConformance, call_typed


class PoseConformance(StageConformance):
    """Checks for :class:`cell.core.stages.PoseEstimator` implementations, fed ground-truth
    boxes of rendered scenes.

    ``max_add_s`` (fraction of the block diameter) and ``min_pass_rate``: the declared
    accuracy — at least ``min_pass_rate`` of the target and base poses must have ADD-S below
    ``max_add_s`` · diameter."""

    stage = "pose"
    max_add_s: ClassVar[float] = 0.1
    min_pass_rate: ClassVar[float] = 0.5

    def test_check_valid_result_on_scenes(self, stage_obj, scenes) -> None:
        for case in scenes.cases():
            res = stage_obj.estimate(case.observation, case.grounding, case.task.instruction)
            assert isinstance(res, PoseResult)
            for T in (res.T_cam_target, res.T_cam_base, res.T_cam_assembly):
                R = T[:3, :3]
                assert np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0
                assert 0.05 < T[2, 3] < 3.0, f"translation z {T[2, 3]:.3f} m is not in front of the camera (metres?)"

    def test_check_accuracy(self, stage_obj, scenes, record_property) -> None:
        ok = []
        for case in scenes.cases():
            res = stage_obj.estimate(case.observation, case.grounding, case.task.instruction)
            for role, T_est, T_true in (("target", res.T_cam_target, case.poses.T_cam_target),
                                        ("base", res.T_cam_base, case.poses.T_cam_base)):
                spec = get_block(case.target_type if role == "target" else case.base_type)
                err = add_s(T_est, T_true, spec.mesh.vertices, spec.symmetry_transforms(36))
                ok.append(err < self.max_add_s * spec.diameter)
        rate = float(np.mean(ok))
        record_property("pass_rate", rate)
        assert rate >= self.min_pass_rate, f"{rate:.2f} of poses within {self.max_add_s}·d < declared {self.min_pass_rate}"

    def test_check_deterministic(self, stage_obj, scenes) -> None:
        if not self.deterministic:
            pytest.skip("declared non-deterministic")
        case = scenes.first()
        a = stage_obj.estimate(case.observation, case.grounding, case.task.instruction)
        b = stage_obj.estimate(case.observation, case.grounding, case.task.instruction)
        assert np.allclose(a.T_cam_target, b.T_cam_target) and np.allclose(a.T_cam_assembly, b.T_cam_assembly)

    def test_check_inputs_not_mutated(self, stage_obj, scenes) -> None:
        case = scenes.first()
        before = fingerprint(case.observation)
        box = case.grounding.target.box_xyxy.copy()
        stage_obj.estimate(case.observation, case.grounding, case.task.instruction)
        assert fingerprint(case.observation) == before and np.array_equal(box, case.grounding.target.box_xyxy)

    def test_check_degenerate_box_typed(self, stage_obj, scenes) -> None:
        case = scenes.first()
        tiny = GroundedPhrase([10.0, 10.0, 11.0, 11.0], 0.5)
        g = GroundingResult(tiny, tiny, case.grounding.image_size, case.task.instruction, case.task.action)
        call_typed(lambda: stage_obj.estimate(case.observation, g, case.task.instruction))

    def test_check_empty_instruction_typed(self, stage_obj, scenes) -> None:
        case = scenes.first()
        call_typed(lambda: stage_obj.estimate(case.observation, case.grounding, ""))

    def test_check_latency(self, stage_obj, scenes, record_property) -> None:
        case = scenes.first()
        s = median_seconds(lambda: stage_obj.estimate(case.observation, case.grounding, case.task.instruction))
        record_property("latency_ms", round(s * 1000, 2))
        assert s < 30.0


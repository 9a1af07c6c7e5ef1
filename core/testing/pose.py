"""Conformance suite for pose stages."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from cell.core.blocks.catalog import get_block
from cell.core.data import GroundedPhrase, GroundingResult, PoseResult
from cell.core.metrics import add_s, rotation_error_deg
from cell.core.testing._util import fingerprint, median_seconds
from cell.core.testing.base import StageConformance, call_typed
from cell.core.testing.grounding import METAMORPHIC_FLOOR
from cell.core.testing.scenes import SceneCase


def _clip(b: np.ndarray, W: int, H: int) -> np.ndarray:
    x1, y1, x2, y2 = (float(v) for v in b)
    x1, y1 = min(max(x1, 0.0), W - 2.0), min(max(y1, 0.0), H - 2.0)
    return np.array([x1, y1, min(max(x2, x1 + 1.0), float(W)), min(max(y2, y1 + 1.0), float(H))])


def empty_table_box(case: SceneCase, size_px: float = 60.0) -> np.ndarray | None:
    """A ``size_px`` square box (xyxy px) that overlaps no block's visible box, by at least
    half its size, nearest the image centre; None if the image has none."""
    W, H = case.observation.width, case.observation.height
    boxes = [np.asarray(b, float) for b in case.boxes.values()]
    pad = size_px / 2
    best, best_d = None, np.inf
    for cy in np.arange(size_px, H - size_px, size_px / 3):
        for cx in np.arange(size_px, W - size_px, size_px / 3):
            b = np.array([cx - pad, cy - pad, cx + pad, cy + pad])
            if any(b[0] - pad < o[2] and o[0] < b[2] + pad and b[1] - pad < o[3] and o[1] < b[3] + pad for o in boxes):
                continue
            d = (cx - W / 2) ** 2 + (cy - H / 2) ** 2
            if d < best_d:
                best, best_d = b, d
    return best


VIEW_TRANSLATION_TOL = 0.2
"""Largest distance (fraction of the block's diameter) between the world positions of one block
estimated from two views: twice the suite's accuracy bar (ADD-S 0.1 · d), two errors within the
bar in opposite directions."""

VIEW_ROTATION_TOL_DEG = 10.0
"""Largest angle (°, up to the block's symmetries) between the world orientations of one block
estimated from two views: twice the 5° of the 5°5cm criterion."""


class PoseConformance(StageConformance):
    """Checks for :class:`cell.core.stages.PoseEstimator` implementations, fed ground-truth
    boxes of rendered scenes.

    ``max_add_s`` (fraction of the block diameter) and ``min_pass_rate``: the declared
    accuracy — at least ``min_pass_rate`` of the target and base poses must have ADD-S below
    ``max_add_s`` · diameter. An implementation may declare a higher bar, never a lower one.

    Metamorphic checks (the output must depend on the boxes): boxes moved by 3 px → poses move
    by less than 0.1 · diameter; target and base exchanged → the poses exchange; a target box on
    empty table → refused or scored ≤ 0.5; the scene seen from a second camera pose → the same
    world poses (:data:`VIEW_TRANSLATION_TOL`, :data:`VIEW_ROTATION_TOL_DEG`). Each holds in at
    least :data:`~cell.core.testing.grounding.METAMORPHIC_FLOOR` of the cases compared; none
    depends on a figure the implementation declares."""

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
        """The fraction of target and base poses within ``max_add_s`` · diameter (ADD-S) of the
        truth with the true boxes, and their median ADD-S (mm), beside the same figures of the
        oracle and of the shipped estimator on the same scenes."""
        from cell.core.testing.reference import reference_figures

        # a declaration only raises the bar: the suite's values are the floor
        max_add_s = min(self.max_add_s, PoseConformance.max_add_s)
        min_rate = max(self.min_pass_rate, PoseConformance.min_pass_rate)

        def errors(stage) -> list[tuple[float, float]]:  # type: ignore[no-untyped-def]
            out = []
            for case in scenes.cases():
                res, _ = call_typed(lambda: stage.estimate(case.observation, case.grounding, case.task.instruction))
                if res is None:  # a refusal is a miss for both poses
                    out += [(float("inf"), get_block(case.target_type).diameter),
                            (float("inf"), get_block(case.base_type).diameter)]
                    continue
                for role, T_est, T_true in (("target", res.T_cam_target, case.poses.T_cam_target),
                                            ("base", res.T_cam_base, case.poses.T_cam_base)):
                    typ = case.target_type if role == "target" else case.base_type
                    err = add_s(T_est[:3, :3], T_est[:3, 3], T_true[:3, :3], T_true[:3, 3], typ)
                    out.append((err, get_block(typ).diameter))
            return out

        def pass_rate(stage) -> float:  # type: ignore[no-untyped-def]
            return float(np.mean([e < max_add_s * d for e, d in errors(stage)]))

        for k, v in reference_figures("pose", stage_obj, scenes, pass_rate).items():
            record_property(k, v)
        errs = errors(stage_obj)
        rate = float(np.mean([e < max_add_s * d for e, d in errs]))
        record_property("pass_rate", round(rate, 4))
        med = float(np.median([e for e, _ in errs]))
        record_property("median_add_s_mm", round(1000.0 * med, 2) if np.isfinite(med) else "refused")
        record_property("bar", f"{min_rate} within {max_add_s}·d (declared {self.min_pass_rate} within {self.max_add_s}·d)")
        assert rate >= min_rate, f"{rate:.2f} of poses within {max_add_s}·d < {min_rate}"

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
        tiny = GroundedPhrase(np.array([10.0, 10.0, 11.0, 11.0]), 0.5)
        g = GroundingResult(tiny, tiny, case.grounding.image_size, case.task.instruction, case.task.action)
        call_typed(lambda: stage_obj.estimate(case.observation, g, case.task.instruction))

    def test_check_empty_instruction_typed(self, stage_obj, scenes) -> None:
        case = scenes.first()
        call_typed(lambda: stage_obj.estimate(case.observation, case.grounding, ""))

    # -- metamorphic checks: the output follows the boxes -------------------------------------
    def _estimate(self, stage_obj, case, grounding, text):  # type: ignore[no-untyped-def]
        res, err = call_typed(lambda: stage_obj.estimate(case.observation, grounding, text))
        return res

    def _close(self, case, T_a, T_b, role: str, tol: float = 0.1) -> bool:  # type: ignore[no-untyped-def]
        typ = case.target_type if role == "target" else case.base_type
        return add_s(T_a[:3, :3], T_a[:3, 3], T_b[:3, :3], T_b[:3, 3], typ) < tol * get_block(typ).diameter

    def _box_checks_apply(self, stage_obj) -> None:  # type: ignore[no-untyped-def]
        if getattr(stage_obj, "privileged", False):
            pytest.skip("privileged stage: it answers from the simulator's truth, not the boxes")

    def test_check_box_jitter_bounded(self, stage_obj, scenes, record_property) -> None:
        """Both boxes moved by a few pixels → each pose moves by less than 0.1 · diameter (ADD-S)."""
        compared, stable = 0, 0
        for case in scenes.cases():
            g = case.grounding
            a = self._estimate(stage_obj, case, g, case.task.instruction)
            if a is None:
                continue
            W, H = g.image_size
            for k, d in enumerate(((3, -2, 2, 3), (-3, 2, -2, -3))):
                t, b = (GroundedPhrase(_clip(getattr(g, r).box_xyxy + np.array(d) * (1 if r == "target" else -1), W, H),
                                       getattr(g, r).score, getattr(g, r).phrase, getattr(g, r).span)
                        for r in ("target", "base"))
                jit = GroundingResult(t, b, g.image_size, g.instruction, g.action)
                b = self._estimate(stage_obj, case, jit, case.task.instruction)
                if b is None:
                    continue
                compared += 1
                stable += int(self._close(case, a.T_cam_target, b.T_cam_target, "target")
                              and self._close(case, a.T_cam_base, b.T_cam_base, "base"))
        record_property("jitter_stable", f"{stable}/{compared}")
        assert compared, "no pose was estimated for the jittered boxes"
        assert stable / compared >= METAMORPHIC_FLOOR, (
            f"boxes moved by 3 px changed a pose by ≥ 0.1 d in {compared - stable} of {compared} cases")

    def test_check_roles_follow_the_boxes(self, stage_obj, scenes, record_property) -> None:
        """Target and base exchanged (boxes and phrases) → the target and base poses exchange."""
        self._box_checks_apply(stage_obj)
        from cell.core.testing.grounding import exchange_phrases

        estimated, compared, swapped = 0, 0, 0
        for case in scenes.cases():
            g, t = case.grounding, case.task
            a = self._estimate(stage_obj, case, g, t.instruction)
            if a is None or t.target_span is None or t.base_span is None:
                continue
            estimated += 1
            text = exchange_phrases(t.instruction, t.target_span, t.base_span)
            sw = GroundingResult(GroundedPhrase(g.base.box_xyxy, g.base.score),
                                 GroundedPhrase(g.target.box_xyxy, g.target.score), g.image_size, text, g.action)
            b = self._estimate(stage_obj, case, sw, text)
            if b is None:  # e.g. the action is impossible the other way round
                continue
            compared += 1
            swapped += int(self._close(case, b.T_cam_target, a.T_cam_base, "base")
                           and self._close(case, b.T_cam_base, a.T_cam_target, "target"))
        record_property("roles_exchanged", f"{swapped}/{compared}")
        assert estimated, "no pose was estimated for the scenes' own boxes: the check cannot tell"
        if not compared:
            pytest.skip("the exchanged task was refused in every scene")
        assert swapped / compared >= METAMORPHIC_FLOOR, (
            f"with the boxes exchanged the poses exchanged in {swapped} of {compared} scenes")

    def test_check_empty_table_box_refused_or_flagged(self, stage_obj, scenes, record_property) -> None:
        """A target box on empty table → a typed refusal, or a target score ≤ 0.5."""
        self._box_checks_apply(stage_obj)
        n, caught = 0, 0
        for case in scenes.cases():
            box = empty_table_box(case)
            if box is None:
                continue
            g = case.grounding
            empty = GroundingResult(GroundedPhrase(box, 0.9), g.base, g.image_size, g.instruction, g.action)
            n += 1
            res, err = call_typed(lambda: stage_obj.estimate(case.observation, empty, case.task.instruction))
            caught += int(err is not None or res.target_score <= 0.5)
        record_property("empty_box_caught", f"{caught}/{n}")
        if not n:
            pytest.skip("no empty table region in the scenes")
        assert caught / n >= METAMORPHIC_FLOOR, (
            f"a box on empty table gave a confident pose in {n - caught} of {n} scenes")

    def test_check_world_pose_agrees_across_views(self, stage_obj, scenes, record_property) -> None:
        """The same blocks seen from two camera poses → one world pose each.

        Per scene: ``estimate`` with the true boxes in the scene's own view, then in a second
        view (:meth:`~cell.core.testing.scenes.ConformanceScenes.second_view`: the arm moved
        through the driver to another survey view with its last joint turned by
        :data:`~cell.core.testing.scenes.SECOND_VIEW_ROLL_DEG`, target and base both well
        visible there), each result mapped to the world frame with its capture's
        ``T_world_cam``. Target and base must each agree: positions within
        :data:`VIEW_TRANSLATION_TOL` · diameter, orientations within
        :data:`VIEW_ROTATION_TOL_DEG` up to the block's symmetries. A stage with an error fixed
        in the camera frame (an offset across the optical axis, a rotation) moves its world
        poses with the camera and fails. Skipped only when no scene has a second view
        showing both blocks."""
        estimated, viewed, compared, agreed = 0, 0, 0, 0
        worst_mm, worst_deg = 0.0, 0.0
        for seed in scenes.seeds:
            case = scenes.activate(seed)
            a = self._estimate(stage_obj, case, case.grounding, case.task.instruction)
            if a is None:
                continue
            estimated += 1
            other = scenes.second_view(seed)  # the live scene is now the second view
            if other is None:
                continue
            viewed += 1
            b = self._estimate(stage_obj, other, other.grounding, case.task.instruction)
            if b is None:
                continue
            compared += 1
            wa = a.in_world(case.observation.camera.T_world_cam)
            wb = b.in_world(other.observation.camera.T_world_cam)
            ok = True
            for role, typ in (("target", case.target_type), ("base", case.base_type)):
                Ta, Tb = wa[f"T_world_{role}"], wb[f"T_world_{role}"]
                dt = float(np.linalg.norm(Ta[:3, 3] - Tb[:3, 3]))
                dr = rotation_error_deg(Tb[:3, :3], Ta[:3, :3], typ)
                worst_mm, worst_deg = max(worst_mm, dt * 1000.0), max(worst_deg, dr)
                ok = ok and dt < VIEW_TRANSLATION_TOL * get_block(typ).diameter and dr < VIEW_ROTATION_TOL_DEG
            agreed += int(ok)
        record_property("views_agree", f"{agreed}/{compared}")
        record_property("view_disagreement_mm", round(worst_mm, 2))
        record_property("view_disagreement_deg", round(worst_deg, 2))
        assert estimated, "no pose was estimated for the scenes' own boxes: the check cannot tell"
        if not viewed:
            pytest.skip("no second camera pose shows both target and base in any scene")
        assert compared, "no pose was estimated in the second view of any scene"
        assert agreed / compared >= METAMORPHIC_FLOOR, (
            f"the world poses of target and base seen from two camera poses differ by more than "
            f"{VIEW_TRANSLATION_TOL}·d or {VIEW_ROTATION_TOL_DEG}° in {compared - agreed} of {compared} scenes "
            f"(worst {worst_mm:.1f} mm, {worst_deg:.1f}°)")

    def test_check_latency(self, stage_obj, scenes, record_property) -> None:
        case = scenes.first()
        s = median_seconds(lambda: stage_obj.estimate(case.observation, case.grounding, case.task.instruction))
        record_property("latency_ms", round(s * 1000, 2))
        assert s < 30.0


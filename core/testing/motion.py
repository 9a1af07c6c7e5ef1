"""Conformance suite for motion stages."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from cell.core.data import GraspRequest, JointLimits, MotionPlan, MotionRequest
from cell.core.registry import StageRegistry
from cell.core.robot.limits import iiwa14_limits
from cell.core.safety.guard import SafetyGuard
from cell.core.testing._util import median_seconds
from cell.core.testing.base import StageConformance, call_typed


class MotionConformance(StageConformance):
    """Checks for :class:`cell.core.stages.MotionPlanner` implementations on rendered scenes
    with ground-truth poses and a grasp from ``grasp_factory`` (default: the installed
    ``pinocchio`` grasp planner). Every trajectory must pass the shared
    :class:`SafetyGuard` for ``limits`` (default: iiwa 14 R820) at ``control_period``."""

    stage = "motion"
    control_period: ClassVar[float] = 0.005

    @pytest.fixture
    def limits(self) -> JointLimits:
        return iiwa14_limits()

    @pytest.fixture
    def grasp_factory(self):  # type: ignore[no-untyped-def]
        from cell.core.discovery import CellPlugins
        cp = CellPlugins()
        try:
            cp.load(["pinocchio"])
            return cp.registry.get("grasp", "pinocchio").create
        except Exception as exc:  # noqa: BLE001
            pytest.skip(f"no grasp planner to feed the motion checks (override grasp_factory): {exc}")

    @pytest.fixture
    def requests(self, scenes, grasp_factory):  # type: ignore[no-untyped-def]
        gp = grasp_factory()
        gp.setup()
        out = []
        for case in scenes.cases():
            greq = GraspRequest(case.observation, case.grounding, case.poses)
            out.append(MotionRequest(scenes.driver.joint_state(), gp.plan_grasp(greq), greq))
        gp.close()
        return out

    def test_check_plans_respect_limits(self, stage_obj, requests, limits) -> None:
        guard = SafetyGuard(limits)
        for req in requests:
            plan = stage_obj.plan_motion(req)
            assert isinstance(plan, MotionPlan) and plan.trajectories, "a plan needs trajectories"
            q = req.joint_state.q
            for tr in plan.trajectories:
                guard.check_trajectory(tr, dt=self.control_period, q_start=q)
                q = tr.q[-1]

    def test_check_plan_grasps_and_releases(self, stage_obj, requests) -> None:
        plan = stage_obj.plan_motion(requests[0])
        widths = [s.gripper.width for s in plan.steps if s.gripper is not None]
        assert widths and min(widths) < requests[0].grasp.width, "the plan never closes the gripper on the block"
        assert widths[-1] >= requests[0].grasp.width - 1e-9, "the plan does not release the block"

    def test_check_unreachable_typed_error(self, stage_obj, requests) -> None:
        req = requests[0]
        g = req.grasp
        far = np.array(g.T_world_tcp_place)
        far[:3, 3] += [5.0, 0.0, 0.0]
        from cell.core.data import Grasp
        bad = Grasp(g.T_world_tcp_grasp, g.T_target_tcp, far, g.width, g.force, g.score)
        res, err = call_typed(lambda: stage_obj.plan_motion(MotionRequest(req.joint_state, bad, req.context)))
        assert err is not None, "a place pose 5 m away must be refused with a typed error"

    def test_check_latency(self, stage_obj, requests, record_property) -> None:
        s = median_seconds(lambda: stage_obj.plan_motion(requests[0]))
        record_property("latency_ms", round(s * 1000, 2))
        assert s < 30.0


__all__ = ["MotionConformance", "StageRegistry"]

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


BASELINE_WAYPOINTS = 12
MIN_SPEED_FRACTION = 0.2
"""The fraction of a joint's velocity limit the fastest joint of a plan must reach somewhere:
a planner may keep below the limits, not crawl (the shipped planner plans at one half)."""
"""Points along a trajectory's path at which the stop-and-go baseline comes to rest."""


def trapezoid_duration(q0: np.ndarray, q1: np.ndarray, limits: JointLimits) -> float:
    """Duration (s) of the synchronised trapezoidal (or triangular) profile from rest at ``q0``
    to rest at ``q1`` within the velocity and acceleration ``limits``: the slowest joint sets it."""
    d = np.abs(np.asarray(q1, float) - np.asarray(q0, float))
    v, a = np.asarray(limits.velocity, float), np.asarray(limits.acceleration, float)
    tri = d <= v ** 2 / a  # never reaches full speed
    t = np.where(tri, 2.0 * np.sqrt(d / a), d / v + v / a)
    return float(t.max()) if len(t) else 0.0


class MotionConformance(StageConformance):
    """Checks for :class:`cell.core.stages.MotionPlanner` implementations on rendered scenes
    with ground-truth poses and a grasp from ``grasp_factory`` (default: the installed
    ``pinocchio`` grasp planner). Every trajectory must pass the shared
    :class:`SafetyGuard` for ``limits`` (default: iiwa 14 R820) at ``control_period``, take
    no longer than a stop-and-go trapezoidal baseline along the same path, and keep the arm and
    gripper clear of the support plane and the base block
    (:mod:`cell.core.testing.clearance`)."""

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

    def test_check_plans_respect_limits(self, stage_obj, requests, limits, record_property) -> None:
        guard = SafetyGuard(limits)
        durations = []
        for req in requests:
            plan = stage_obj.plan_motion(req)
            assert isinstance(plan, MotionPlan) and plan.trajectories, "a plan needs trajectories"
            q = req.joint_state.q
            for step in plan.steps:
                if step.trajectory is None:
                    continue
                if step.contact is not None:  # a guarded step's alternatives start where it starts
                    for alt in step.contact.alternatives:
                        qa = q
                        for tr in (s.trajectory for s in alt if s.trajectory is not None):
                            guard.check_trajectory(tr, dt=self.control_period, q_start=qa)
                            qa = tr.q[-1]
                guard.check_trajectory(step.trajectory, dt=self.control_period, q_start=q)
                q = step.trajectory.q[-1]
            durations.append(plan.duration)
        record_property("planned", f"{len(durations)}/{len(requests)}")
        record_property("median_plan_s", round(float(np.median(durations)), 2))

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

    def test_check_no_slower_than_stop_and_go(self, stage_obj, requests, limits, record_property) -> None:
        """Each trajectory takes no longer than a synchronised trapezoidal profile that stops at
        :data:`BASELINE_WAYPOINTS` points along the same path, with the velocity and
        acceleration the trajectory itself reaches (its peak fractions of the limits): a planner
        may keep below the limits, but must use what it allows itself."""
        ratios = []
        for req in requests:
            plan = stage_obj.plan_motion(req)
            for tr in plan.trajectories:
                sv = max(float(np.max(np.abs(tr.qd) / limits.velocity)), 1e-3)
                sa = max(float(np.max(np.abs(tr.qdd) / limits.acceleration)), 1e-3)
                used = JointLimits(limits.names, limits.lower, limits.upper, limits.velocity * sv,
                                   limits.acceleration * sa)
                idx = np.unique(np.linspace(0, len(tr.t) - 1, BASELINE_WAYPOINTS).round().astype(int))
                base = sum(trapezoid_duration(tr.q[a], tr.q[b], used) for a, b in zip(idx[:-1], idx[1:]))
                if base > 1e-3:
                    ratios.append((tr.t[-1] - tr.t[0]) / base)
        record_property("duration_vs_stop_and_go", round(float(np.max(ratios)), 3) if ratios else None)
        assert ratios, "no trajectory with motion to compare"
        assert max(ratios) <= 1.0, (f"a trajectory takes {max(ratios):.2f}× the time of a stop-and-go trapezoidal "
                                    f"profile along the same path")

    def test_check_uses_the_speed_the_limits_allow(self, stage_obj, requests, limits, record_property) -> None:
        """Somewhere in every plan one joint moves at :data:`MIN_SPEED_FRACTION` of its velocity
        limit or faster: with the stop-and-go comparison above (which uses the plan's own peak
        speeds), a plan can be neither wasteful along its path nor slow throughout."""
        peaks = []
        for req in requests:
            plan = stage_obj.plan_motion(req)
            fr = [float(np.max(np.abs(tr.qd) / limits.velocity)) for tr in plan.trajectories if len(tr.t) > 1]
            if fr:
                peaks.append(max(fr))
        assert peaks, "no trajectory with motion to compare"
        record_property("peak_speed_fraction", round(min(peaks), 3))
        assert min(peaks) >= MIN_SPEED_FRACTION, (
            f"the fastest joint of a plan reaches only {min(peaks):.2f} of its velocity limit "
            f"(at least {MIN_SPEED_FRACTION} expected)")

    def test_check_plans_stay_clear_of_plane_and_base(self, stage_obj, requests, scenes, record_property) -> None:
        """Every plan keeps the gripper and the arm links clear of the support plane and of the
        base block along all its trajectories, checked from the robot model alone
        (:func:`cell.core.testing.clearance.plan_clearance`: gripper points at least
        :data:`~cell.core.testing.clearance.GRIPPER_PLANE_MARGIN` above the plane and outside
        the base block's box except in the final approach and the retreat from the release;
        arm link origins :data:`~cell.core.testing.clearance.LINK_CLEARANCE` from both), against
        the true poses of the request."""
        from cell.core.testing.clearance import plan_clearance

        found = []
        for req in requests:
            plan = stage_obj.plan_motion(req)
            w = req.context.world_poses
            case = scenes.case_of(req.context.observation)
            tt = req.context.poses.target_type or (case.target_type if case else None)
            bt = req.context.poses.base_type or (case.base_type if case else None)
            assert tt is not None and bt is not None, "the request names no block types to check against"
            found.append(plan_clearance(plan, w["T_world_base"], bt, w["T_world_target"], tt))
        assert found, "no request to plan"
        record_property("gripper_above_plane_mm", round(1000 * min(c.gripper_plane for c in found), 1))
        record_property("gripper_from_base_mm", round(1000 * min(c.gripper_base for c in found), 1))
        record_property("links_clearance_mm", round(1000 * min(min(c.link_plane, c.link_base) for c in found), 1))
        bad = [c.violation for c in found if c.violation is not None]
        assert not bad, f"{len(bad)} of {len(found)} plans hit the support plane or the base block: {bad[0]}"

    def test_check_latency(self, stage_obj, requests, record_property) -> None:
        s = median_seconds(lambda: stage_obj.plan_motion(requests[0]))
        record_property("latency_ms", round(s * 1000, 2))
        assert s < 30.0


__all__ = ["MotionConformance", "StageRegistry"]

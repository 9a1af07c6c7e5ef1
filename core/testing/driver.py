"""Conformance suite for drivers (simulated, emulated or real behind a loopback test double)."""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np
import pytest

from cell.core.data import GripperCommand, JointTrajectory, Observation
from cell.core.errors import NotConnected, SafetyViolation
from cell.core.stages import StageContext
from cell.core.testing.base import StageConformance


def smooth_move(q0: np.ndarray, q1: np.ndarray, names: tuple[str, ...], T: float, n: int = 201) -> JointTrajectory:
    """Rest-to-rest cosine move from ``q0`` to ``q1`` (rad) in ``T`` s."""
    t = np.linspace(0.0, T, n)
    s = 0.5 - 0.5 * np.cos(np.pi * t / T)
    sd = 0.5 * np.pi / T * np.sin(np.pi * t / T)
    sdd = 0.5 * (np.pi / T) ** 2 * np.cos(np.pi * t / T)
    dq = q1 - q0
    return JointTrajectory(t, q0 + np.outer(s, dq), np.outer(sd, dq), np.outer(sdd, dq), names)


class DriverConformance(StageConformance):
    """Checks for :class:`cell.core.stages.Driver` implementations.

    ``tracking_tolerance`` (rad) after a short move; ``stop_bound_s``: how fast ``stop()``
    must return."""

    stage = "driver"
    tracking_tolerance: ClassVar[float] = 2e-3
    stop_bound_s: ClassVar[float] = 0.1

    @pytest.fixture
    def stage_obj(self, stage_factory):  # type: ignore[no-untyped-def]
        obj = stage_factory()
        obj.setup(StageContext(plugin="conformance-driver"))
        yield obj
        obj.close()

    def test_check_setup_close_idempotent(self, stage_factory) -> None:  # type: ignore[override]
        obj = stage_factory()
        obj.close()
        obj.setup(StageContext())
        obj.setup(StageContext())
        obj.close()
        obj.close()
        assert not obj.ready

    def test_check_not_connected_before_setup(self, stage_factory) -> None:
        obj = stage_factory()
        for call in (obj.capture, obj.joint_state):
            with pytest.raises(NotConnected):
                call()

    def test_check_limits_match_joints(self, stage_obj) -> None:
        lim = stage_obj.joint_limits
        js = stage_obj.joint_state()
        assert tuple(js.names) == tuple(lim.names)
        assert np.all(js.q >= lim.lower) and np.all(js.q <= lim.upper)

    def test_check_capture(self, stage_obj) -> None:
        obs = stage_obj.capture()
        assert isinstance(obs, Observation)
        if self.needs_depth:
            assert obs.depth is not None

    def test_check_tracks_a_short_move(self, stage_obj) -> None:
        js = stage_obj.joint_state()
        q1 = js.q + 0.05
        stage_obj.execute(smooth_move(js.q, q1, js.names, 1.0))
        assert np.abs(stage_obj.joint_state().q - q1).max() < self.tracking_tolerance
        stage_obj.execute(smooth_move(stage_obj.joint_state().q, js.q, js.names, 1.0))

    def test_check_refuses_limit_violation_without_moving(self, stage_obj) -> None:
        js = stage_obj.joint_state()
        lim = stage_obj.joint_limits
        q1 = js.q.copy()
        q1[1] = lim.upper[1] + 0.2
        with pytest.raises(SafetyViolation) as ei:
            stage_obj.execute(smooth_move(js.q, q1, js.names, 8.0))
        assert ei.value.joint == lim.names[1]
        assert np.abs(stage_obj.joint_state().q - js.q).max() < 1e-4, "the arm moved on a refused trajectory"

    def test_check_survey_views_are_reachable_joint_positions(self, stage_obj) -> None:
        """``survey_views()`` is a list (possibly empty) of finite joint-position arrays inside
        the limits, and the arm reaches the first with a move through ``execute``."""
        views = stage_obj.survey_views()
        assert isinstance(views, list)
        lim = stage_obj.joint_limits
        for q in views:
            q = np.asarray(q, dtype=np.float64)
            assert q.shape == (len(lim.names),) and np.all(np.isfinite(q))
            assert np.all(q > lim.lower) and np.all(q < lim.upper), "a survey view outside the joint limits"
        if views:
            js = stage_obj.joint_state()
            goal = np.asarray(views[0], dtype=np.float64)
            T = max(1.0, 2.0 * float(np.max(np.abs(goal - js.q) / (0.3 * lim.velocity))))
            stage_obj.execute(smooth_move(js.q, goal, js.names, T, n=max(201, int(T / 0.005) + 1)))
            assert np.abs(stage_obj.joint_state().q - goal).max() < self.tracking_tolerance

    def test_check_gripper_and_stop(self, stage_obj, record_property) -> None:
        held = stage_obj.gripper(GripperCommand(0.14, 0.2, 20.0))
        assert isinstance(held, bool)
        t0 = time.perf_counter()
        stage_obj.stop()
        dt = time.perf_counter() - t0
        record_property("stop_s", dt)
        assert dt < self.stop_bound_s

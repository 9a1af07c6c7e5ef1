"""Every first-party motion and driver plugin passes its conformance suite (the learned
perception plugins have theirs beside their own tests)."""

import pytest

from cell.core.testing import DriverConformance, GraspConformance, MotionConformance


def _factory(plugin: str, stage: str, config=None):
    from cell.core.discovery import CellPlugins
    cp = CellPlugins()
    cp.load([plugin])
    entry = cp.registry.get(stage, plugin)
    return lambda: entry.create(config)


class TestPinocchioGraspConformance(GraspConformance):
    @pytest.fixture
    def stage_factory(self):
        return _factory("pinocchio", "grasp")


class TestPinocchioMotionConformance(MotionConformance):
    @pytest.fixture
    def stage_factory(self):
        return _factory("pinocchio", "motion")


class TestIiwaEmulatedDriverConformance(DriverConformance):
    """The FRI driver against its in-process Sunrise emulator (PyBullet plant: arm, gripper and
    camera) on loopback (a free port), with the simulation quality profile (a loaded machine
    misses cycles a real controller would not tolerate); the suite's own tracking bound."""

    @pytest.fixture
    def stage_factory(self):
        from cell.plugins.hardware.iiwa.driver import IiwaConfig
        cfg = IiwaConfig(port=0, emulate="pybullet", emulator_quality="simulation", receive_timeout=1.0,
                         realtime_priority=20)
        return _factory("iiwa", "driver", cfg)


from cell.core.testing import PoseConformance  # noqa: E402
from cell.plugins.pose.lanpose.estimator import LanPoseEstimator  # noqa: E402

_LANPOSE = LanPoseEstimator.conformance


class TestLanPoseShippedConformance(PoseConformance):
    """lanpose with its shipped weights and the expectations its stage class declares."""

    max_add_s = _LANPOSE["max_add_s"]
    min_pass_rate = _LANPOSE["min_pass_rate"]
    expected_failures = _LANPOSE.get("expected_failures", {})

    @pytest.fixture
    def stage_factory(self):
        return _factory("lanpose", "pose")

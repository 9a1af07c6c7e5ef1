"""Conformance suites for stage implementations, first- and third-party alike.

Subclass the suite of your stage in a test module and supply the ``stage_factory`` fixture::

    from cell.core.testing import GroundingConformance

    class TestMyGrounder(GroundingConformance):
        min_iou = 0.5                                   # the accuracy you declare
        expected_failures = {"check_deterministic": "sampling decoder"}

        @pytest.fixture
        def stage_factory(self):
            return lambda: MyGrounder(MyConfig())

Checks are methods named ``test_check_*`` (ids ``check_*``); expected failures run strict, so
a check that starts passing is reported. Capability flags (``needs_depth``, ``needs_gpu``,
``deterministic``) gate checks. ``cell plugins check NAME --conformance`` runs the suites of
every stage a plugin provides and prints a table.
"""

from cell.core.testing.base import StageConformance
from cell.core.testing.driver import DriverConformance
from cell.core.testing.grasp import GraspConformance
from cell.core.testing.grounding import GroundingConformance
from cell.core.testing.motion import MotionConformance
from cell.core.testing.pose import PoseConformance
from cell.core.testing.scenes import ConformanceScenes, SceneCase

SUITES = {
    "grounding": GroundingConformance,
    "pose": PoseConformance,
    "grasp": GraspConformance,
    "motion": MotionConformance,
    "driver": DriverConformance,
}
"""Stage name → its conformance suite."""

__all__ = ["StageConformance", "GroundingConformance", "PoseConformance", "GraspConformance", "MotionConformance",
           "DriverConformance", "ConformanceScenes", "SceneCase", "SUITES"]

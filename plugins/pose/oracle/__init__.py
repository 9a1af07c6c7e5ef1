"""``oracle-pose``: ground-truth poses from the simulator oracle (privileged)."""

from __future__ import annotations

from cell.core.data import GroundingResult, Observation, PoseResult
from cell.core.errors import PluginError
from cell.core.hookspecs import hookimpl
from cell.core.stages import PoseEstimator, StageContext


class OraclePose(PoseEstimator):
    """Returns the true target, base and assembly poses in the capture's camera frame.
    **Privileged**: refuses to run without a simulator oracle (a real robot)."""

    privileged = True

    def _setup(self, context: StageContext) -> None:
        if context.oracle is None:
            raise PluginError("oracle-pose is privileged: it needs a simulated driver with a ground-truth oracle "
                              "(e.g. pybullet) and refuses to run on a real robot", plugin="oracle-pose", stage="pose")

    def estimate(self, observation: Observation, grounding: GroundingResult, instruction: str) -> PoseResult:
        assert self.context is not None and self.context.oracle is not None
        return self.context.oracle.true_poses()


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    """Register ``oracle-pose``."""
    registry.add("pose", "oracle-pose", OraclePose)

"""``oracle-grounding``: ground-truth boxes from the simulator oracle (privileged)."""

from __future__ import annotations

from cell.core.data import GroundingResult, Observation
from cell.core.errors import InstructionError, PluginError
from cell.core.hookspecs import hookimpl
from cell.core.stages import Grounder, StageContext


class OracleGrounder(Grounder):
    """Returns the true visible boxes of the scene task's target and base — the upper bound
    for evaluating the other stages. **Privileged**: refuses to run without a simulator oracle
    (a real robot). It grounds the scene's task, whatever text it is given."""

    privileged = True

    def _setup(self, context: StageContext) -> None:
        if context.oracle is None:
            raise PluginError("oracle-grounding is privileged: it needs a simulated driver with a ground-truth "
                              "oracle (e.g. pybullet) and refuses to run on a real robot",
                              plugin="oracle-grounding", stage="grounding")

    def ground(self, observation: Observation, instruction: str) -> GroundingResult:
        assert self.context is not None and self.context.oracle is not None
        if not isinstance(instruction, str) or not instruction.strip():
            raise InstructionError("the instruction is empty")
        return self.context.oracle.true_grounding((observation.width, observation.height))


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    """Register ``oracle-grounding``."""
    registry.add("grounding", "oracle-grounding", OracleGrounder)

"""The stage implementation. Replace the body of ``ground`` with your method."""

from __future__ import annotations

from dataclasses import dataclass

from cell.core.data import GroundedPhrase, GroundingResult, Observation
from cell.core.errors import InstructionError
from cell.core.stages import Grounder, StageContext


@dataclass(frozen=True)
class CentreConfig:
    """Section ``[myplugin]`` of cell.toml; ``--set myplugin.fraction=0.3`` overrides it.

    ``fraction``: box side as a fraction of the image size."""

    fraction: float = 0.25


class CentreGrounder(Grounder):
    """Boxes the image centre for both roles: the smallest honest grounding stage, to be
    replaced by yours. Load models in ``_setup``, never in ``__init__``."""

    config_cls = CentreConfig

    def _setup(self, context: StageContext) -> None:
        pass  # load weights, open devices …

    def ground(self, observation: Observation, instruction: str) -> GroundingResult:
        if not instruction.strip():
            raise InstructionError("the instruction is empty")  # typed errors, never bare ones
        w, h = observation.width, observation.height
        f = self.config.fraction
        box = [w * (0.5 - f / 2), h * (0.5 - f / 2), w * (0.5 + f / 2), h * (0.5 + f / 2)]
        g = GroundedPhrase(box, 0.1)
        return GroundingResult(g, g, (w, h), instruction)

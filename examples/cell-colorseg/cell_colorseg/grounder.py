"""The ``colorseg`` Grounder: segmentation + rules, no learning."""

from __future__ import annotations

from dataclasses import dataclass

from cell.core.data import GroundedPhrase, GroundingResult, Observation
from cell.core.errors import AmbiguousReference, NothingGrounded
from cell.core.stages import Grounder

from cell_colorseg.parse import Mention, parse_instruction
from cell_colorseg.segment import Blob, segment


@dataclass(frozen=True)
class ColorSegConfig:
    """``max_distance``: CIELAB distance to a block colour; ``min_area``: smallest blob (px)."""

    max_distance: float = 28.0
    min_area: int = 120


def _matches(blob: Blob, m: Mention) -> bool:
    return (m.color is None or blob.color == m.color) and (m.type is None or blob.type == m.type)


def _relation_holds(blob: Blob, anchor: Blob, relation: str) -> bool:
    du, dv = blob.centre[0] - anchor.centre[0], blob.centre[1] - anchor.centre[1]
    return {"left": du < -5, "right": du > 5, "front": dv > 5, "behind": dv < -5}[relation]


class ColorSegGrounder(Grounder):
    """Colour blobs + shape rules + a rule-based parser."""

    config_cls = ColorSegConfig

    def _resolve(self, blobs: list[Blob], m: Mention, role: str, text: str) -> Blob:
        cands = [b for b in blobs if _matches(b, m)]
        if m.relation is not None and m.anchor is not None and len(cands) > 1:
            anchors = [b for b in blobs if _matches(b, m.anchor)]
            if len(anchors) == 1:
                cands = [b for b in cands if b is not anchors[0] and _relation_holds(b, anchors[0], m.relation)]
        phrase = text[m.span[0]:m.span[1]]
        if not cands:
            raise NothingGrounded(f"{role} {phrase!r}: no matching block in view")
        if len(cands) > 1:
            top = sorted(cands, key=lambda b: -b.area)
            if top[0].area < 1.5 * top[1].area:
                raise AmbiguousReference(f"{role} {phrase!r} fits {len(cands)} blocks", role=role,
                                         candidates=[(b.box, 0.5) for b in cands])
            cands = top[:1]
        return cands[0]

    def ground(self, observation: Observation, instruction: str) -> GroundingResult:
        parsed = parse_instruction(instruction)
        blobs = segment(observation.rgb, max_distance=self.config.max_distance, min_area=self.config.min_area,
                        depth=observation.depth, intrinsics=observation.camera.intrinsics)
        t = self._resolve(blobs, parsed.target, "target", instruction)
        b = self._resolve([x for x in blobs if x is not t], parsed.base, "base", instruction)

        def gp(blob: Blob, m: Mention) -> GroundedPhrase:
            return GroundedPhrase(list(blob.box), 0.5, instruction[m.span[0]:m.span[1]], m.span)

        return GroundingResult(gp(t, parsed.target), gp(b, parsed.base), (observation.width, observation.height),
                               instruction, parsed.action)

"""Typed errors of the instruction generator.

Bad inputs (names, ids, splits) are :class:`~cell.core.errors.ValidationError`; a scene that
cannot be described, or text that cannot be parsed, is an :class:`~cell.core.errors.InstructionError`.
Unknown block types and colours raise the vocabulary's own errors, re-exported here.
"""

from __future__ import annotations

from cell.core.blocks.vocabulary import UnknownBlockError, UnknownColorError
from cell.core.errors import InstructionError, ValidationError

__all__ = [
    "BlockNotInSceneError",
    "DuplicateBlockIdError",
    "NoUniqueReferenceError",
    "SameBlockError",
    "TemplateSplitError",
    "UnknownActionError",
    "UnknownBlockError",
    "UnknownColorError",
    "UnknownPhraseError",
    "UnknownSplitError",
    "UnknownTemplateError",
]


class UnknownActionError(ValidationError):
    """An action name that is not in :data:`cell.core.data.actions.ACTIONS`."""


class UnknownTemplateError(ValidationError):
    """A template id that no template has."""


class UnknownSplitError(ValidationError):
    """A split name other than ``"train"``, ``"held_out"`` or ``"novel"``."""


class TemplateSplitError(ValidationError):
    """A held-out or novel template was requested for the ``"train"`` split."""


class BlockNotInSceneError(ValidationError):
    """A block id that no block of the scene has."""


class DuplicateBlockIdError(ValidationError):
    """Two blocks of one scene share an id."""


class SameBlockError(ValidationError):
    """Target and base of an instruction are the same block."""


class NoUniqueReferenceError(InstructionError):
    """No referring expression the generator knows denotes exactly this block of the scene.

    ``block_id`` is the block that could not be described.
    """

    def __init__(self, message: str, *, block_id: int) -> None:
        super().__init__(message)
        self.block_id = block_id


class UnknownPhraseError(InstructionError):
    """Text in which no known action phrasing or referring expression is found."""

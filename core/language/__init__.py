"""CLEVR-Ref+-style assembly instructions: templates, referring expressions, action phrasings.

Modules, one concept each:

* :mod:`.scene` — :class:`SceneBlock` (id, type, colour, camera-frame position in metres);
* :mod:`.phrases` — verb/preposition phrasings of the seven actions, train and held out;
* :mod:`.templates` — sentence frames with stable ids and :data:`TEMPLATE_SPLITS`;
* :mod:`.referring` — expression structures, :func:`resolve` on a scene, unique sampling;
* :mod:`.parsing` — phrase text back to its structure;
* :mod:`.instruction` — :func:`generate_instruction` with exact character spans;
* :mod:`.errors` — the typed errors.
"""

from cell.core.language.errors import (BlockNotInSceneError, DuplicateBlockIdError, NoUniqueReferenceError,
                                       SameBlockError, TemplateSplitError, UnknownActionError,
                                       UnknownBlockError, UnknownColorError, UnknownPhraseError,
                                       UnknownSplitError, UnknownTemplateError)
from cell.core.language.instruction import Instruction, generate_instruction
from cell.core.language.parsing import parse_expression
from cell.core.language.phrases import PHRASES, ActionPhrase, match_action, phrase_to_action, phrasings
from cell.core.language.referring import (RELATION_MARGIN_M, RefExp, Relation, describe, referring_expressions,
                                          render, resolve)
from cell.core.language.scene import SceneBlock
from cell.core.language.templates import TEMPLATE_SPLITS, TEMPLATES, Template, get_template

__all__ = [
    "ActionPhrase", "BlockNotInSceneError", "DuplicateBlockIdError", "Instruction", "NoUniqueReferenceError",
    "PHRASES", "RELATION_MARGIN_M", "RefExp", "Relation", "SameBlockError", "SceneBlock", "TEMPLATES",
    "TEMPLATE_SPLITS", "Template", "TemplateSplitError", "UnknownActionError", "UnknownBlockError",
    "UnknownColorError", "UnknownPhraseError", "UnknownSplitError", "UnknownTemplateError", "describe",
    "generate_instruction", "get_template", "match_action", "parse_expression", "phrase_to_action", "phrasings",
    "referring_expressions", "render", "resolve",
]

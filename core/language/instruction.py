"""Assembly instructions: a template filled with an action phrasing and two referring expressions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Collection, Sequence

import numpy as np

from cell.core.language.errors import SameBlockError, TemplateSplitError
from cell.core.language.phrases import ActionPhrase, check_action, phrasings
from cell.core.language.referring import RefExp, describe
from cell.core.language.scene import SceneBlock, block_by_id, check_scene
from cell.core.language.templates import Span, check_split, fill, get_template, templates_for

_ENDINGS: tuple[str, ...] = ("", ".", "!")
_ENDING_P: tuple[float, ...] = (0.4, 0.5, 0.1)


@dataclass(frozen=True)
class Instruction:
    """A generated instruction and its grounding labels.

    ``target_span`` / ``base_span``: ``(start, end)`` character offsets into ``text``, end
    exclusive; ``text[start:end]`` is the whole referring phrase of that block, starting with
    the article ("the", or "The" at the start of a sentence). ``target_expression`` /
    ``base_expression`` are their meanings (see :func:`~cell.core.language.referring.resolve`),
    ``phrasing`` the verb and preposition used for ``action``.
    """

    text: str
    target_span: Span
    base_span: Span
    action: str
    target_id: int
    base_id: int
    template_id: str
    split: str
    target_expression: RefExp
    base_expression: RefExp
    phrasing: ActionPhrase

    @property
    def target_phrase(self) -> str:
        """``text[target_span]``."""
        return self.text[self.target_span[0]:self.target_span[1]]

    @property
    def base_phrase(self) -> str:
        """``text[base_span]``."""
        return self.text[self.base_span[0]:self.base_span[1]]


def _pick(items: Sequence, rng: np.random.Generator):
    return items[int(rng.integers(len(items)))]


def generate_instruction(scene: Sequence[SceneBlock], target_id: int, base_id: int, action: str,
                         rng: np.random.Generator, *, split: str = "train",
                         template_id: str | None = None, anchors: Collection[int] | None = None) -> Instruction:
    """Generate a CLEVR-Ref+-style instruction to do ``action`` with target on base.

    ``scene``: the blocks, positions in the OpenCV camera frame (metres); relations in the text
    are as seen from that camera. ``split="train"`` uses only training templates, phrasings and
    expression forms; ``split="held_out"`` uses held-out phrasings and expression forms and,
    unless ``template_id`` names one (any template is allowed there), a held-out template;
    ``split="novel"`` is the same as ``"held_out"`` except that the template is drawn from the
    novel ones. ``anchors``: the ids of the blocks a spatial relation may name as its anchor
    (None: any block of ``scene``), e.g. the blocks the picture shows recognisably; a
    reference is still unique among all of ``scene``. The output depends only on the inputs
    and the state of ``rng``.

    Raises :class:`~cell.core.language.errors.UnknownActionError`, ``UnknownSplitError``,
    ``UnknownTemplateError``, ``TemplateSplitError`` (held-out or novel template with ``split="train"``),
    ``DuplicateBlockIdError``, ``BlockNotInSceneError``, ``SameBlockError`` and
    ``NoUniqueReferenceError`` (a block that no expression denotes uniquely).
    """
    check_action(action)
    check_split(split)
    blocks = check_scene(scene)
    block_by_id(blocks, target_id)
    block_by_id(blocks, base_id)
    if target_id == base_id:
        raise SameBlockError(f"target and base are the same block ({target_id})", field="base_id", value=base_id)
    held_out = split != "train"  # "held_out" and "novel" share the held-out phrasings and expression forms
    if template_id is not None:
        template = get_template(template_id)
        if template.split != "train" and not held_out:
            raise TemplateSplitError(f"template {template_id!r} belongs to split {template.split!r} and cannot "
                                     f"be used for split 'train'", field="template_id", value=template_id)
    else:
        template = _pick(templates_for(split), rng)
    phrase = _pick(phrasings(action, held_out=held_out), rng)
    target_expr, target_text = describe(blocks, target_id, rng, held_out=held_out, anchors=anchors)
    base_expr, base_text = describe(blocks, base_id, rng, held_out=held_out, anchors=anchors)
    text, target_span, base_span = fill(template, verb=phrase.verb, prep=phrase.prep,
                                        obj1=target_text, obj2=base_text)
    if rng.random() < 0.5:
        text = text[0].upper() + text[1:]
    if not text.endswith("?"):
        text += _ENDINGS[int(rng.choice(len(_ENDINGS), p=_ENDING_P))]
    return Instruction(text=text, target_span=target_span, base_span=base_span, action=action,
                       target_id=int(target_id), base_id=int(base_id), template_id=template.id, split=split,
                       target_expression=target_expr, base_expression=base_expr, phrasing=phrase)

"""A reading written in the words the grounding network was trained on.

The grounding network (mdetr) learned to align boxes with the template language of ``cell
datagen``. :func:`canonical_instruction` writes what the reader understood in that language —
"insert the yellow peg into the blue block with the hole" for "could ya shove the lemon pin in
the blue socket" — so the network grounds the meaning, not the wording. A reference naming no
type says "block"; one naming neither colour nor type is "the block".
"""

from __future__ import annotations

from cell.core.blocks.vocabulary import TYPE_NOUNS
from cell.core.language.phrases import phrasings
from cell.core.language.referring import RELATION_WORDS
from cell.core.reader.reader import ReadInstruction, ReadReference

GENERIC = "block"


def _head(color: str | None, type_: str | None) -> str:
    noun = TYPE_NOUNS[type_][0] if type_ is not None else GENERIC
    return f"the {color} {noun}" if color is not None else f"the {noun}"


def canonical_reference(ref: ReadReference) -> str:
    """The reference in the training vocabulary: "the blue cube left of the red bar"."""
    text = _head(ref.color, ref.type)
    if ref.relation is not None:
        text += f" {RELATION_WORDS[ref.relation]} {_head(ref.anchor_color, ref.anchor_type)}"
    return text


def canonical_instruction(reading: ReadInstruction) -> tuple[str, tuple[int, int], tuple[int, int]]:
    """(text, target span, base span) of a request (:meth:`ReadInstruction.require` first):
    "<verb> <target> <prep> <base>" with the action's first training phrasing."""
    reading.require()
    assert reading.action is not None and reading.target is not None and reading.base is not None
    phrase = phrasings(reading.action)[0]
    t, b = canonical_reference(reading.target), canonical_reference(reading.base)
    head = f"{phrase.verb} "
    text = f"{head}{t} {phrase.prep} {b}"
    ts = (len(head), len(head) + len(t))
    bs = (ts[1] + len(phrase.prep) + 2, len(text))
    return text, ts, bs

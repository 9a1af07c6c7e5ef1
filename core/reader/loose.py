"""Whether a reference's block type rests only on a loose noun.

People call blocks of several types by the same noun: "the green box" may be the cube, the
block with the hole or a lying bar; "slab", "plate" and "board" are said of bars and tongues
alike (:data:`~cell.core.language.lexicon.AMBIGUOUS_NOUNS`). The reader still gives such a
reference the type it found likeliest. :func:`loose_noun` tells the grounder when that type is
only a guess, so that a block the guessed type does not find is looked for again by the rest
of the phrase (colour, place, relation). A phrase that names the type by another word ("the
green box with the hole", "the red cube") is not loose: its type is meant, and a block of that
type that is not in view is refused.
"""

from __future__ import annotations

import re

from cell.core.language.lexicon import AMBIGUOUS_NOUNS, NOUNS
from cell.core.reader.reader import ReadReference

OPENING_WORDS: frozenset[str] = frozenset({"hole", "holed", "holes", "opening", "groove", "grooved", "slot",
                                           "slotted", "notch", "notched", "channel", "socket"})
"""Words that name a block's opening, and with it its type."""

_LOOSE = frozenset(n for n in AMBIGUOUS_NOUNS if " " not in n)
_TYPE_WORDS = frozenset(n for names in NOUNS.values() for n in names if " " not in n) - _LOOSE


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z]+", text.lower())


def loose_noun(ref: ReadReference, text: str) -> bool:
    """True when ``ref``'s own words in ``text`` (its anchor's left out) call the block by a
    noun of several types and name neither a type-specific noun nor an opening."""
    end = ref.anchor_span[0] if ref.anchor_span is not None else ref.span[1]
    words = _words(text[ref.span[0]:end])
    if not any(w in _LOOSE or (w.endswith("s") and w[:-1] in _LOOSE) for w in words):
        return False
    return not any(w in OPENING_WORDS or w in _TYPE_WORDS for w in words)

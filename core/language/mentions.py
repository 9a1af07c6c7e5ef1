"""Where an instruction mentions blocks: every substring that reads as a referring expression.

A *mention* is a run of whole words starting with "the" that :func:`~cell.core.language.parsing.
parse_expression` reads as a :class:`~cell.core.language.referring.RefExp` with the block
vocabulary ("the crimson cube left of the blue bar", "the rod that is navy", "the piece").
Nested readings are all listed ("the cube" inside "the cube left of the bar"): which one a
sentence means is for the caller to decide (e.g. a role tagger's constrained decoding).
The search knows the vocabulary, not the sentence frames, so it finds the mentions in phrasings
it has never seen ("onto the blue box, would you lower the peg").

The *governor* of a mention is the word(s) right before it, lower-cased ("into", "put",
"the target is"): a cue to the mention's role for :func:`governed_by`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from cell.core.language.referring import RefExp

_WORD = re.compile(r"[A-Za-z]+")

MAX_WORDS: int = 16
"""The longest mention considered, in words (a relational phrase has at most ~12)."""


@dataclass(frozen=True)
class Mention:
    """Characters ``[start, end)`` of ``text`` that read as ``expr``."""

    start: int
    end: int
    text: str
    expr: RefExp

    def overlaps(self, other: "Mention") -> bool:
        """Whether the two mentions share a character."""
        return self.start < other.end and other.start < self.end


def find_mentions(text: str, max_words: int = MAX_WORDS) -> list[Mention]:
    """Every mention in ``text`` (ordered by start, then length), nested ones included."""
    from cell.core.language.errors import UnknownPhraseError
    from cell.core.language.parsing import parse_expression

    words = list(_WORD.finditer(text))
    found: list[Mention] = []
    for i, w in enumerate(words):
        if w.group().lower() != "the":
            continue
        for j in range(i + 1, min(i + max_words, len(words))):
            s, e = w.start(), words[j].end()
            piece = text[s:e]
            if any(ch in piece for ch in ",;:!?."):
                break  # a mention never crosses punctuation
            try:
                expr = parse_expression(piece)
            except UnknownPhraseError:
                continue
            found.append(Mention(s, e, piece, expr))
    return found


def governed_by(text: str, mention: Mention, phrases: tuple[str, ...]) -> bool:
    """Whether ``mention`` directly follows one of ``phrases`` (whole words, any case),
    e.g. ``governed_by("put the cube into the box", m, ("into",))`` for the mention "the box"."""
    before = " ".join(text[:mention.start].lower().split())
    return any(before == p or before.endswith(" " + p) for p in (" ".join(q.lower().split()) for q in phrases))

"""A place said right after a reference that the reader left out of it.

In a long sentence the reader sometimes ends a reference at its noun and misses where the
speaker says the block is: "under the blue cylinder in the middle, not the blue one in the
corner" is read as "the blue cylinder", and two blue cylinders in view make it ambiguous.
:func:`place_after` finds such a place as evidence for the grounder to try when a reference is
ambiguous; it never decides a reference on its own (the grounder keeps the refusal unless the
place singles out one block).

The words looked at run from the end of the reference (or of its anchor) to the first of: the
other reference, the end of the sentence, a word that turns to something else ("not",
"rather", "instead", "ignore", "except", "but", "and", "then") or a word that begins the request
("it", "move", "put", …: :data:`STOP_WORDS`), at most :data:`MAX_WORDS` words.
Nothing is found for a reference said under a negation (:data:`NEGATIONS` just before it).
A preposition the reference's span swallowed ("the white slab in" of "the white slab in the
middle") is looked at too. In them, the first of these gives the place: a phrase of
:data:`~cell.core.language.lexicon.PLACES` (longest match, whole words, its "the" optional: "at
upper right") with no "of" in the two words after it ("to the left of the red block", "to the
right side of it" name a relation, not a place), or "the" + a word of :data:`~cell.core.language.lexicon.PLACE_ADJECTIVES` (+ a colour
word) + "one" ("the lower red one").
"""

from __future__ import annotations

import re

from cell.core.language.lexicon import COLOR_WORDS, PLACE_ADJECTIVES, PLACES
from cell.core.reader.reader import ReadReference

MAX_WORDS = 14
"""Words after a reference that are looked at."""

STOP_WORDS: frozenset[str] = frozenset({"not", "rather", "instead", "ignore", "except", "but", "and", "then",
                                        "nor", "unlike", "than", "it", "move", "put", "place", "set", "stack",
                                        "insert", "push", "drop", "lay", "stand", "slide", "bring", "take", "grab",
                                        "pick", "fit", "carry", "lift", "go", "goes", "should", "needs"})
"""Words after which the text no longer describes the reference: a turn to another block, or the
start of the request itself."""

NEGATIONS: frozenset[str] = frozenset({"not", "rather", "than", "leave", "leaving", "ignore", "ignoring", "instead",
                                       "except", "unlike", "nor", "avoid", "don't", "dont", "never"})
"""Words that, among the :data:`NEGATION_REACH` words before a reference, say it is a block that
takes no part ("leave the orange cylinder on the right alone", "not the blue one in the corner"):
a reader that gave it a role anyway has misread the sentence, and the place said after it is no
evidence for that role."""

NEGATION_REACH = 3
"""Words before a reference that are looked at for a negation."""

ADJACENT_NEGATIONS: frozenset[str] = frozenset({"leave", "leaving"})
"""Negations that count only right before the reference: "leave the red cube alone" rules the cube
out, "leave it on the red cube in the middle" places the block on it."""

SWALLOWED: frozenset[str] = frozenset({"in", "at", "on", "near", "up", "down", "by", "toward", "towards", "from"})
"""Prepositions a reference's span may end with that begin its place."""

_WORD = re.compile(r"[a-z]+(?:['’-][a-z]+)*|[.;:!?]")


def _phrases() -> tuple[tuple[tuple[str, ...], str], ...]:
    out: set[tuple[tuple[str, ...], str]] = set()
    for place, phrases in PLACES.items():
        for p in phrases:
            words = tuple(_WORD.findall(p.lower()))
            out.add((words, place))
            out.add((tuple(w for w in words if w != "the"), place))
    return tuple(sorted(out, key=lambda item: (-len(item[0]), item)))


_PHRASES = _phrases()
_ADJECTIVES: dict[str, str] = {w: place for place, words in PLACE_ADJECTIVES.items() for w in words if " " not in w}
_COLOURS = frozenset(w for words in COLOR_WORDS.values() for w in words if " " not in w)


def _window(text: str, start: int, end: int) -> list[str]:
    words: list[str] = []
    for w in _WORD.findall(text[start:end].lower()):
        if w in ".;:!?" or w in STOP_WORDS:
            break
        words.append(w)
        if len(words) >= MAX_WORDS:
            break
    return words


def place_after(ref: ReadReference, text: str, other: ReadReference | None = None) -> str | None:
    """The place (a key of :data:`~cell.core.language.lexicon.PLACES`) said in ``text`` right
    after ``ref`` (see the module docstring), or None. ``other``: the instruction's other
    reference, where the words looked at end."""
    before = _WORD.findall(text[:ref.span[0]].lower())[-NEGATION_REACH:]
    if any(w in NEGATIONS and (w not in ADJACENT_NEGATIONS or k == len(before) - 1) for k, w in enumerate(before)):
        return None
    start = max(ref.span[1], ref.anchor_span[1] if ref.anchor_span is not None else 0)
    end = len(text)
    if other is not None and other.span[0] >= start:
        end = other.span[0]
    last = _WORD.findall(text[ref.span[0]:start].lower())[-1:]
    words = [w for w in last if w in SWALLOWED] + _window(text, start, end)
    for i in range(len(words)):
        for phrase, place in _PHRASES:
            n = len(phrase)
            if tuple(words[i:i + n]) == phrase and "of" not in words[i + n:i + n + 2]:
                return place
        if words[i] == "the" and i + 2 < len(words) and words[i + 1] in _ADJECTIVES:
            rest = words[i + 2:i + 4]
            if rest[:1] == ["one"] or (len(rest) == 2 and rest[0] in _COLOURS and rest[1] == "one"):
                return _ADJECTIVES[words[i + 1]]
    return None

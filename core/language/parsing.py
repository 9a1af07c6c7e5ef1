"""Rule-based reading of a generated referring phrase back into its meaning (:class:`RefExp`).

The inverse of :func:`~cell.core.language.referring.render` for the generator's own vocabulary,
useful to rule-based grounding baselines and to check spans.
"""

from __future__ import annotations

from cell.core.blocks.vocabulary import COLOR_SYNONYMS, TYPE_NOUNS
from cell.core.language.errors import UnknownPhraseError
from cell.core.language.referring import GENERIC_NOUNS, RELATION_WORDS, Relation, RefExp

_NOUN_TO_TYPE: dict[str, str | None] = {n: t for t, nouns in TYPE_NOUNS.items() for n in nouns}
_NOUN_TO_TYPE.update({n: None for n in GENERIC_NOUNS})
_COLOR_WORD: dict[str, str] = {w: c for c, words in COLOR_SYNONYMS.items() for w in words}


def _parse_head(words: str, original: str) -> tuple[str | None, str | None]:
    if not words.startswith("the "):
        raise UnknownPhraseError(f"a referring phrase starts with 'the': {original!r}")
    rest = words[4:]
    if " that is " in rest:
        noun, color_word = rest.split(" that is ", 1)
    else:
        first, _, tail = rest.partition(" ")
        color_word, noun = (first, tail) if first in _COLOR_WORD and tail else ("", rest)
    if noun not in _NOUN_TO_TYPE or (color_word and color_word not in _COLOR_WORD):
        raise UnknownPhraseError(f"unknown noun or colour in {original!r}")
    return _NOUN_TO_TYPE[noun], (_COLOR_WORD[color_word] if color_word else None)


def parse_expression(phrase: str) -> RefExp:
    """Meaning of a phrase such as "The crimson cube left of the blue bar" or "the cube that is red".

    Case and repeated whitespace are ignored. Raises :class:`UnknownPhraseError`.
    """
    words = " ".join(phrase.lower().split())
    cut = None
    for kind, rel in RELATION_WORDS.items():
        i = words.find(f" {rel} the ")
        if i >= 0 and (cut is None or i < cut[0]):
            cut = (i, kind, rel)
    if cut is None:
        return RefExp(*_parse_head(words, phrase))
    i, kind, rel = cut
    head = words[:i].removesuffix(" that is")
    anchor = words[i + len(rel) + 2:]
    return RefExp(*_parse_head(head, phrase), relation=Relation(kind, RefExp(*_parse_head(anchor, phrase))))

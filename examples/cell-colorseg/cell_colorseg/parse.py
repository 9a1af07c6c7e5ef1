"""A rule-based instruction parser: which words name the target and which the base."""

from __future__ import annotations

import re
from dataclasses import dataclass

from cell.core.blocks.vocabulary import COLOR_SYNONYMS, TYPE_NOUNS
from cell.core.errors import InstructionError
from cell.core.language import match_action

_GENERIC = ("block", "object", "piece")
_RELATIONS = {"left of": "left", "right of": "right", "in front of": "front", "behind": "behind"}


@dataclass(frozen=True)
class Mention:
    """A referring phrase: its character ``span``, ``color`` and ``type`` (None when not
    said), and an optional spatial ``relation`` to an ``anchor`` mention."""

    span: tuple[int, int]
    color: str | None
    type: str | None
    relation: str | None = None
    anchor: "Mention | None" = None


@dataclass(frozen=True)
class Parsed:
    """The target and base mentions and the action of an instruction."""

    target: Mention
    base: Mention
    action: str | None


def _mentions(text: str) -> list[Mention]:
    low = text.lower()
    nouns = sorted(((n, t) for t, ns in TYPE_NOUNS.items() for n in ns), key=lambda x: -len(x[0]))
    nouns += [(g, None) for g in _GENERIC]
    colors = {w: c for c, ws in COLOR_SYNONYMS.items() for w in ws}
    found: list[Mention] = []
    taken = [False] * len(low)
    for noun, typ in nouns:
        for m in re.finditer(r"\b" + re.escape(noun) + r"\b", low):
            s, e = m.span()
            if any(taken[s:e]):
                continue
            for i in range(s, e):
                taken[i] = True
            start = s
            before = low[:s].rstrip().split(" ")
            color = None
            if before and before[-1] in colors:
                color = colors[before[-1]]
                start = low.rfind(before[-1], 0, s)
            art = low.rfind("the ", 0, start)
            if art != -1 and art >= start - 5:
                start = art
            found.append(Mention((start, e), color, typ))
    found.sort(key=lambda m: m.span[0])
    return found


def parse_instruction(text: str) -> Parsed:
    """Find target and base phrases, attaching relation anchors ("left of the red cube").
    Raises :class:`InstructionError` for an empty text or fewer than two references."""
    if not text or not text.strip():
        raise InstructionError("the instruction is empty")
    low = text.lower()
    ms = _mentions(text)
    roles: list[Mention] = []
    i = 0
    while i < len(ms):
        m = ms[i]
        if i + 1 < len(ms):
            gap = low[m.span[1]:ms[i + 1].span[0]]
            rel = next((r for k, r in _RELATIONS.items() if k in gap and len(gap.strip()) <= len(k) + 8), None)
            if rel is not None and "it" not in gap.split():
                m = Mention(m.span, m.color, m.type, rel, ms[i + 1])
                i += 1
        roles.append(m)
        i += 1
    if len(roles) < 2:
        raise InstructionError(f"could not find a target and a base in {text!r}")
    try:
        phrase = match_action(text)
        action, prep = phrase.action, phrase.prep
    except Exception:  # noqa: BLE001 - an unknown phrasing leaves the action unparsed
        action, prep = None, None
    first, second = roles[0], roles[1]
    base_first = ("is the base" in low[first.span[1]:first.span[1] + 20]
                  or low.lstrip().startswith("find ")
                  or (prep is not None and 0 <= low.find(prep) < first.span[0]))
    return Parsed(second, first, action) if base_first else Parsed(first, second, action)

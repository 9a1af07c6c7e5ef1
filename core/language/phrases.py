"""How each of the seven assembly actions is said: a verb and a preposition around the target.

A phrasing is used as ``<verb> <target> <prep> <base>`` ("put the peg into the socket"), or with a
pronoun, "<verb> it <prep> <base>". Some phrasings are *held out*: they never appear in the
``"train"`` split, so an evaluation on the ``"held_out"`` split measures generalisation to new
verbs. Every (verb, prep) pair belongs to exactly one action, so the pair alone decides the
action (:func:`phrase_to_action`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from cell.core.data.actions import ACTIONS
from cell.core.language.errors import UnknownActionError, UnknownPhraseError


@dataclass(frozen=True)
class ActionPhrase:
    """One way to say ``action``: ``verb`` before the target, ``prep`` before the base.

    ``held_out`` phrasings are kept out of the training split.
    """

    action: str
    verb: str
    prep: str
    held_out: bool = False


def _p(action: str, pairs: tuple[tuple[str, str], ...], held_out: bool = False) -> tuple[ActionPhrase, ...]:
    return tuple(ActionPhrase(action, v, p, held_out) for v, p in pairs)


PHRASES: tuple[ActionPhrase, ...] = (
    # --- training phrasings ---
    *_p("insert", (("insert", "into"), ("put", "into"), ("plug", "into"), ("push", "into"))),
    *_p("combine", (("combine", "with"), ("join", "with"), ("slide", "into"), ("fit", "into"),
                    ("assemble", "together with"))),
    *_p("stack", (("stack", "on"), ("put", "upon"), ("place", "on top of"), ("set", "on"))),
    *_p("front", (("assemble", "to the front of"), ("put", "in front of"), ("place", "in front of"),
                  ("attach", "to the front of"))),
    *_p("right", (("assemble", "to the right of"), ("place", "to the right of"), ("put", "to the right of"),
                  ("attach", "to the right side of"))),
    *_p("left", (("assemble", "to the left of"), ("place", "to the left of"), ("put", "to the left of"),
                 ("attach", "to the left side of"))),
    *_p("back", (("assemble", "to the back of"), ("put", "behind"), ("place", "behind"),
                 ("attach", "to the back of"))),
    # --- held-out phrasings: verbs never seen in training ---
    *_p("insert", (("drop", "into"), ("lower", "into")), held_out=True),
    *_p("combine", (("connect", "with"), ("mate", "with")), held_out=True),
    *_p("stack", (("pile", "on"), ("rest", "on top of")), held_out=True),
    *_p("front", (("position", "in front of"), ("move", "to the front of")), held_out=True),
    *_p("right", (("position", "to the right of"), ("move", "to the right side of")), held_out=True),
    *_p("left", (("position", "to the left of"), ("move", "to the left side of")), held_out=True),
    *_p("back", (("position", "behind"), ("move", "to the back of")), held_out=True),
)
"""Every phrasing, training ones first."""

_BY_PAIR: dict[tuple[str, str], ActionPhrase] = {(p.verb, p.prep): p for p in PHRASES}
assert len(_BY_PAIR) == len(PHRASES), "a (verb, prep) pair must belong to one action"


def check_action(action: str) -> str:
    """Return ``action`` if it is one of the seven actions, else raise :class:`UnknownActionError`."""
    if action not in ACTIONS:
        raise UnknownActionError(f"unknown action {action!r}; known: {', '.join(ACTIONS)}",
                                 field="action", value=action)
    return action


def phrasings(action: str, *, held_out: bool = False) -> tuple[ActionPhrase, ...]:
    """The training phrasings of ``action`` (``held_out=False``) or its held-out ones (``True``)."""
    check_action(action)
    return tuple(p for p in PHRASES if p.action == action and p.held_out == held_out)


def phrase_to_action(verb: str, prep: str) -> str:
    """The action a (verb, prep) pair says, e.g. ``("put", "upon") -> "stack"``.

    Case and surrounding/duplicate whitespace are ignored. Raises :class:`UnknownPhraseError`.
    """
    key = (" ".join(verb.lower().split()), " ".join(prep.lower().split()))
    phrase = _BY_PAIR.get(key)
    if phrase is None:
        raise UnknownPhraseError(f"no action is phrased as {key[0]!r} … {key[1]!r}")
    return phrase.action


def _word_re(words: str) -> re.Pattern[str]:
    return re.compile(r"\b" + r"\s+".join(re.escape(w) for w in words.split()) + r"\b")


_VERB_RE = {p.verb: _word_re(p.verb) for p in PHRASES}
_PREP_RE = {p.prep: _word_re(p.prep) for p in PHRASES}
_PRONOUN_RE = {(p.verb, p.prep): _word_re(f"{p.verb} it {p.prep}") for p in PHRASES}


def match_action(text: str) -> ActionPhrase:
    """Best-effort rule-based guess of the phrasing (hence action) used in an instruction.

    Candidates are phrasings whose verb and preposition both occur as whole words in ``text``
    (in any order, so "behind the bar, put the cube" works). Ranking: an exact
    "<verb> it <prep>" sequence first, then the longest verb + prep. It can be fooled when a
    referring expression contains a relation word that is also an action preposition
    ("put the cube in front of the bar behind the peg" is ambiguous English anyway).
    Raises :class:`UnknownPhraseError` when no phrasing matches.
    """
    low = text.lower()
    best: tuple[tuple[bool, int], ActionPhrase] | None = None
    for p in PHRASES:
        if not (_VERB_RE[p.verb].search(low) and _PREP_RE[p.prep].search(low)):
            continue
        score = (_PRONOUN_RE[(p.verb, p.prep)].search(low) is not None, len(p.verb) + len(p.prep))
        if best is None or score > best[0]:
            best = (score, p)
    if best is None:
        raise UnknownPhraseError(f"no action phrasing found in {text!r}")
    return best[1]

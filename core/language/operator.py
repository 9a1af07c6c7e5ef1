"""Operator-style instructions with their meaning: training material for the learned reader.

:func:`generate_operator_example` writes one sentence the way people instruct a robot — polite or
curt, with pickup steps, pronouns, fronted or verb-less goals, spoken fillers, dropped articles,
lower case and typos, shades of colour, size words and positions in the picture — together with
its :class:`Reading`: the action (``None`` for anything that is no assembly request: a question,
chatter, an unsupported action, nonsense) and, per role, the character span of the reference,
the colour and type it names, and a one-hop spatial relation to an anchor.

Words and frames come from :mod:`cell.core.language.lexicon`, each split by construction into a
training and a held-out part (``variety``). A share of the sentences comes from the template
generator (:func:`cell.core.language.generate_instruction`), so the reader also reads the
datasets' own instructions.

Action rules for the joining verbs, as a person means them: "put / slide / fit X into Y" is an
insertion, and a combination when Y is named as a slotted block; "join / connect X with Y" is a
combination, and an insertion when Y is named as a block with a hole. When the named types do
not allow the action ("insert the cube into the cylinder"), the reading still says what was
asked: the pose stage refuses it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from cell.core.blocks.vocabulary import BLOCK_TYPES, COLORS
from cell.core.data.actions import ACTIONS
from cell.core.language import lexicon as lx

Span = tuple[int, int]

TAGS: tuple[str, ...] = ("O", "T", "TA", "B", "BA")
"""Token tags: outside, target reference, the target's relation anchor, base, base anchor."""

NEGATIVE_SHARE: float = 0.15
"""Share of examples that are no assembly request."""
TEMPLATE_SHARE: float = 0.15
"""Share of examples written by the template generator."""
CLARIFY_SHARE: float = 0.08
"""Share of references followed by an aside saying which block it is not ("(not the red one)")."""
BESIDE_SHARE: float = 0.3
"""Share of side actions said with a preposition that names no side ("next to"), the side said
after the base ("next to the bar, on its left"; "beside the cube, towards the top of the picture")."""
CONFIRM_SHARE: float = 0.2
"""Share of the other side actions that say the side again after the base ("above the bar, on its
top side in the picture")."""
PAIR_SHARE: float = 0.25
"""Of the references said by a place adjective, the share said among a pair ("the lower of
the two blue bars")."""
PURPOSE_SHARE: float = 0.05
"""Share of requests that start with a reason ("for the next test, …")."""
PLACE_ADJECTIVE_SHARE: float = 0.35
"""Share of references with a place that say it as an adjective ("the left one")."""
PREAMBLE_SHARE: float = 0.3
"""Share of requests whose reference names a place that first remark on the look-alikes
("there are two green cubes. …")."""
ANAPHORA_SHARE: float = 0.5
"""Share of references after such a remark that only say which of the look-alikes ("the left
one", "the one at the bottom"): the colour and type they mean are the remark's."""
TWIN_SHARE: float = 0.4
"""Share of such remarks after which the target and the base are the two look-alikes ("two white
cubes here. move the one at the bottom below the one near the top")."""
OPENING_NOUN_SHARE: float = 0.5
"""Share of joining requests whose preposition names the base's opening ("into the hole in") that
call the base by its shape only ("the blue box"): the type meant is still the holed or slotted block."""
SHAPE_SHARE: float = 0.25
"""Share of references that say the block's shape before the noun ("the long flat bar"); a
shape word with a noun of several types names the type ("the long green box" is a bar)."""
AMBIGUOUS_NOUN_SHARE: float = 0.4
"""Share of those that use a noun of several types ("slab", "board", "box") with the shape word,
or, for a block with an opening, a shape noun and what opening it has ("the square block with
the round hole in its top")."""
APPOSITIVE_SHARE: float = 0.1
"""Share of references followed by a second description of the same block ("the yellow slab, the
one up at the top"); a place or shape it names is the reference's."""
POSTURE_SHARE: float = 0.08
"""Share of references that say how the block sits ("lying flat", "standing on its edge")."""
NEAR_SHARE: float = 0.08
"""Share of references placed by another block without a side ("the pin next to the green cube")."""
RELATIVE_SHARE: float = 0.12
"""Share of requests whose second-named block is placed from the first with a pronoun ("the
purple box right above it"): no relation the reader transcribes, and not the action."""
EXCLUSION_SHARE: float = 0.15
"""Share of requests with a remark about a block that takes no part ("the red cube is not
involved", "rather than the white slab on the left")."""
DISTRACTOR_ASIDE_SHARE: float = 0.06
"""Share of references followed by an aside naming another block in full ("(not the white one
at the bottom left)", "rather than the big purple box")."""

@dataclass(frozen=True)
class RefReading:
    """What one reference says: its character ``span`` in the text, the ``color`` and ``type``
    it names (None: not named), a spatial ``relation`` kind (``left``, ``right``, ``front``,
    ``behind``) to an anchor whose ``anchor_color`` / ``anchor_type`` it names, the anchor's
    character span, and the ``place`` in the picture it names (a key of
    :data:`cell.core.language.lexicon.PLACES`: "the cube in the top left")."""

    span: Span
    color: str | None = None
    type: str | None = None
    relation: str | None = None
    anchor_color: str | None = None
    anchor_type: str | None = None
    anchor_span: Span | None = None
    place: str | None = None


@dataclass(frozen=True)
class Reading:
    """The meaning of an instruction: ``action`` (None: not an assembly request) and the target
    and base references (None when there is no request)."""

    action: str | None
    target: RefReading | None = None
    base: RefReading | None = None


@dataclass(frozen=True)
class OperatorExample:
    """A sentence, its meaning and which generator wrote it (``source``: ``operator``,
    ``template`` or the negative kind: ``question``, ``chatter``, ``unsupported``,
    ``nonsense``, ``destination``)."""

    text: str
    reading: Reading
    source: str


@dataclass
class _Ref:
    type: str | None
    color: str | None
    relation: str | None = None
    anchor: "_Ref | None" = None
    place: str | None = None
    anaphoric: bool = False
    """Said as one of look-alikes named before ("the left one"): colour and type come from there."""
    noun: str | None = None
    """The noun to say instead of one of the type's own."""
    kind: str | None = None
    """The block's type even where the words do not name it (what a shape word can say)."""
    relative: bool = False
    """Placed from the block named before it, by a pronoun ("the purple box right above it")."""


@dataclass
class _Writer:
    """Accumulates ``(text, tag)`` segments into one sentence with exact spans."""

    rng: np.random.Generator
    variety: str
    style: str
    parts: list[tuple[str, str]] = field(default_factory=list)

    def pick(self, items: Sequence[str]) -> str:
        pool = lx.part(items, self.variety)
        return pool[int(self.rng.integers(len(pool)))]

    def add(self, text: str, tag: str = "O") -> None:
        for w in text.split():
            self.parts.append((w, tag))


def _pick(items: Sequence, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    return items[int(rng.integers(len(items)))]


def _typo(word: str, rng: np.random.Generator) -> str:
    letters = [i for i, c in enumerate(word) if c.isalpha()]
    if len(letters) < 3:
        return word
    i = _pick(letters[1:], rng)
    kind = int(rng.integers(4))
    if kind == 0 and i + 1 < len(word) and word[i + 1].isalpha():
        return word[:i] + word[i + 1] + word[i] + word[i + 2:]
    if kind == 1:
        return word[:i] + word[i + 1:]
    if kind == 2:
        return word[:i] + word[i] + word[i:]
    keys = "qwertyuiopasdfghjklzxcvbnm"
    k = keys.index(word[i].lower()) if word[i].lower() in keys else 0
    return word[:i] + keys[(k + _pick((-1, 1), rng)) % len(keys)] + word[i + 1:]


def _reference(w: _Writer, ref: _Ref, tag: str, *, anchor: bool = False) -> None:
    """Write a reference to ``ref`` with ``tag`` (the anchor with ``tag + "A"``); a form that
    names no type ("the red one") clears ``ref.type``."""
    rng = w.rng
    det = "the"
    r = rng.random()
    if w.style == "terse" and r < 0.6:
        det = ""
    elif r < 0.05:
        det = "that"
    elif r < 0.09:
        det = "this"
    elif r < 0.12:
        det = "a"
    elif r < 0.14:
        det = "your"
    elif r < 0.2:
        det = ""
    if ref.anaphoric and not anchor:
        _anaphor(w, ref, tag)
        return
    opening = None
    if ref.noun is not None:
        noun = ref.noun
    else:
        noun = w.pick(lx.NOUNS[ref.type]) if ref.type is not None else w.pick(lx.GENERIC_NOUNS)
    color = w.pick(lx.COLOR_WORDS[ref.color]) if ref.color is not None else None
    size = w.pick(lx.SIZE_WORDS) if (not anchor and rng.random() < 0.15) else None
    if ref.kind is not None and ref.noun is None and rng.random() < SHAPE_SHARE:
        if ref.kind in lx.OPENING_DESCRIPTIONS:
            if rng.random() < AMBIGUOUS_NOUN_SHARE:  # "the square block with the round hole in its top"
                noun, opening = w.pick(lx.SHAPE_NOUNS), w.pick(lx.OPENING_DESCRIPTIONS[ref.kind])
                ref.type = ref.kind
        else:
            shape = w.pick(lx.SHAPE_WORDS[ref.kind])
            size = shape if size is None or rng.random() < 0.5 else f"{size} {shape}"
            if rng.random() < AMBIGUOUS_NOUN_SHARE or ref.type is None:
                noun = w.pick(lx.AMBIGUOUS_NOUNS)
            ref.type = ref.kind  # the shape names it
    form = rng.random()
    place_adj = None
    if ref.place is not None and not anchor and rng.random() < PLACE_ADJECTIVE_SHARE:
        place_adj = w.pick(lx.PLACE_ADJECTIVES[ref.place])  # "the left one", "the upper red cube"
        det = "the"
    if place_adj is not None and rng.random() < PAIR_SHARE:  # "the lower of the two blue bars"
        words = [det, place_adj, _pick(("of the two", "one of the two", "of both", "of the 2"), rng), color,
                 _plural(noun)]
    elif place_adj is not None:
        words = [det, place_adj, color, noun if rng.random() < 0.6 else _pick(("one", "piece"), rng)]
        if words[-1] in ("one", "piece"):
            ref.type = None
    elif opening is not None:
        words = [det, size, color, noun, opening]
    elif color is None or anchor or form < 0.72:
        words = [det, size, color, noun]
    elif form < 0.8:
        words = [det, size, noun, _pick(("that is", "which is", "that's", "in", "painted", "coloured"), rng), color]
    elif form < 0.86:
        words = [det, size, f"{color}-coloured" if " " not in color else color, noun]
    elif form < 0.95:
        words = [det, size, color, _pick(("one", "thing", "piece"), rng)]
        if size is None or size in lx.SIZE_WORDS:
            ref.type = None  # the noun no longer names the type (a shape word still does)
    else:
        words = [det, color]
        ref.type = None
    w.add(" ".join(x for x in words if x), tag)
    if anchor:
        return
    if rng.random() < POSTURE_SHARE:
        if ref.kind in lx.TYPE_POSTURES and rng.random() < 0.6:
            w.add(w.pick(lx.TYPE_POSTURES[ref.kind]), tag)
            if ref.type is None and ref.color is not None:  # "the red piece standing on its edge"
                ref.type = ref.kind
        else:
            w.add(w.pick(lx.POSTURES), tag)
    if ref.relation is not None and ref.anchor is not None:
        w.add(w.pick(lx.RELATION_WORDS[ref.relation]), tag)
        _reference(w, ref.anchor, tag + "A", anchor=True)
    elif ref.place is not None and place_adj is None:
        w.add(w.pick(lx.PLACES[ref.place]), tag)
    elif ref.relative:
        w.add(w.pick(lx.RELATIVE_PLACES), tag)
    elif rng.random() < NEAR_SHARE:  # "next to the green cube": part of the reference, no relation read
        w.add(w.pick(lx.NEAR_WORDS), tag)
        _reference(w, _Ref(_pick(BLOCK_TYPES, rng), _pick([c for c in COLORS if c != ref.color], rng)), tag,
                   anchor=True)
    elif rng.random() < 0.05:
        w.add(w.pick(lx.UNPLACED), tag)
    if rng.random() < APPOSITIVE_SHARE:
        _appositive(w, ref, tag)
    if rng.random() < CLARIFY_SHARE:  # an aside that only says which block it is not: outside the reference
        other = _pick([c for c in COLORS if c != ref.color], rng)
        aside = w.pick(lx.CLARIFY).replace("{C}", w.pick(lx.COLOR_WORDS[other]))
        w.add(aside.replace("{PL}", w.pick(lx.PLACES[_pick(tuple(lx.PLACES), rng)])))
    elif rng.random() < DISTRACTOR_ASIDE_SHARE:  # "(not the white one at the bottom left)": outside it
        lead = _pick(("(not", ", not", ", rather than", "- not", ", and not"), rng)
        w.add(lead)
        _distractor(w, ref)
        if lead == "(not":
            _close_paren(w)


def _close_paren(w: _Writer) -> None:
    """End the last word written with ")"."""
    text, tag = w.parts[-1]
    w.parts[-1] = (text + ")", tag)


def _appositive(w: _Writer, ref: _Ref, tag: str) -> None:
    """A second description of ``ref`` after it ("the yellow slab, the one up at the top"): a place
    it names becomes the reference's where the reference had none; a shape word names the type."""
    rng = w.rng
    if ref.relation is not None:  # its anchor already says which block
        return
    frame = w.pick(lx.APPOSITIVES)
    if "{S}" in frame:
        if ref.kind not in lx.SHAPE_WORDS:
            frame = ", the one {PL}"
        else:
            frame = frame.replace("{S}", w.pick(lx.SHAPE_WORDS[ref.kind]))
            ref.type = ref.kind
    if "{PO}" in frame:
        frame = frame.replace("{PO}", w.pick(lx.POSTURES))
    if "{PL}" in frame:
        if ref.place is None:
            ref.place = _pick(tuple(lx.PLACES), rng)
        frame = frame.replace("{PL}", w.pick(lx.PLACES[ref.place]))
    lead, rest = (frame[:1], frame[1:]) if frame[:1] in ",(" else ("", frame)
    w.add(lead + rest.strip() if lead == "(" else (lead + " " + rest).strip(), tag)


def _exclusion(w: _Writer, ref: _Ref) -> None:
    """A remark about a block like ``ref`` that takes no part ("the red cube is not involved")."""
    frame = w.pick(lx.EXCLUSIONS)
    head, _, tail = frame.partition("{X}")
    w.add(head)
    _distractor(w, ref)
    if tail.startswith(")"):
        _close_paren(w)
        tail = tail[1:]
    w.add(tail)


def _distractor(w: _Writer, ref: _Ref) -> None:
    """A reference, outside any role, to a block that looks like ``ref`` (its type or its colour,
    often with a place): what a person says to rule it out."""
    rng = w.rng
    kind = ref.kind or _pick(BLOCK_TYPES, rng)
    if rng.random() < 0.5:
        other = _Ref(kind, _pick([c for c in COLORS if c != ref.color], rng), kind=kind)
    else:
        other_type = _pick([t for t in BLOCK_TYPES if t != kind], rng)
        other = _Ref(other_type, ref.color, kind=other_type)
    if rng.random() < 0.5:
        other.place = _pick(tuple(lx.PLACES), rng)
    sub = _Writer(rng, w.variety, "clean")
    _reference(sub, other, "O")
    for text, _ in sub.parts:
        w.add(text)


def _plural(noun: str) -> str:
    """The plural of a noun phrase ("box" → "boxes", "block with the slot" → "blocks with the slot")."""
    words = noun.split(" ")
    i = next((k - 1 for k, x in enumerate(words) if k > 0 and x in ("with", "that", "of", "w/")), len(words) - 1)
    x = words[i]
    words[i] = x + "es" if x.endswith(("s", "x", "sh", "ch")) else x[:-1] + "ies" if x.endswith("y") and x[-2:-1] not in "aeiou" else x + "s"
    return " ".join(words)


def _anaphor(w: _Writer, ref: _Ref, tag: str) -> None:
    """Write ``ref`` as one of the look-alikes a remark named: by its place only ("the left one",
    "the one at the bottom", "that one in the top left"); its colour and type stay the remark's."""
    rng = w.rng
    assert ref.place is not None
    if rng.random() < 0.5:
        w.add(f"the {w.pick(lx.PLACE_ADJECTIVES[ref.place])} {_pick(('one', 'one', 'piece'), rng)}", tag)
    else:
        w.add(_pick(("the one", "the one", "that one", "the one that is", "the one that's"), rng), tag)
        w.add(w.pick(lx.PLACES[ref.place]), tag)


def _random_ref(rng: np.random.Generator, type_: str | None, avoid_color: str | None = None,
                relation_p: float = 0.15) -> _Ref:
    colors = [c for c in COLORS if c != avoid_color]
    color: str | None = _pick(colors, rng)
    named_type: str | None = type_
    r = rng.random()
    if r < 0.18:
        named_type = None
    elif r < 0.3:
        color = None
    ref = _Ref(named_type, color, kind=type_)
    if rng.random() < relation_p:
        ref.relation = _pick(("left", "right", "front", "behind"), rng)
        a_type = _pick(BLOCK_TYPES, rng)
        a_color = _pick([c for c in COLORS if c != color], rng)
        if rng.random() < 0.3:
            a_type = None
        elif rng.random() < 0.2:
            a_color = None
        ref.anchor = _Ref(a_type, a_color)
    elif rng.random() < 0.15:
        ref.place = _pick(tuple(lx.PLACES), rng)
    return ref


def _types_for(action: str, rng: np.random.Generator) -> tuple[str, str]:
    """(target type, base type): mostly a pair the action allows, sometimes any pair."""
    if rng.random() < 0.25:
        t, b = _pick(BLOCK_TYPES, rng), _pick(BLOCK_TYPES, rng)
        return t, b
    if action == "insert":
        return "peg", "hole_block"
    if action == "combine":
        return "tongue", "slot_block"
    return _pick(BLOCK_TYPES, rng), _pick(BLOCK_TYPES, rng)


def _verb_prep(w: _Writer, action: str) -> tuple[str, str]:
    """(verb, preposition) for ``action``."""
    rng = w.rng
    if action in ("insert", "combine"):
        if rng.random() < 0.6:
            verb = w.pick(lx.VERBS["into"])
            prep = w.pick(lx.PREPS["insert" if action == "insert" else "combine"])
        else:
            verb, prep = w.pick(lx.VERBS["join"]), w.pick(lx.PREPS["join"])
        return verb, prep
    if action == "stack":
        return w.pick(lx.VERBS["stack"]), w.pick(lx.PREPS["stack"])
    return w.pick(lx.VERBS["side"]), w.pick(lx.PREPS[action])


_SLOT_WORDS = re.compile(r"\b(slot|groove|channel|notch)\b")
_HOLE_WORDS = re.compile(r"\b(hole|opening)\b")


def _joining_action(verb: str, prep: str, base_type: str | None, intended: str) -> str:
    """The action a joining phrase says, by the rules of the module docstring."""
    if _SLOT_WORDS.search(prep):
        return "combine"
    if _HOLE_WORDS.search(prep):
        return "insert"
    if base_type == "slot_block":
        return "combine"
    if base_type == "hole_block":
        return "insert"
    join_family = verb in lx.VERBS["join"] and verb not in lx.VERBS["into"]
    into_prep = prep in lx.PREPS["insert"] or prep in ("into", "in", "inside")
    if join_family and not into_prep:
        return "combine"
    if not join_family and into_prep:
        return "insert"
    return intended


FRAMES: tuple[str, ...] = (
    "{V} {T} {P} {B}",
    "{PU} {T} and {V} it {P} {B}",
    "{P} {B}, {V} {T}",
    "{B} is the base: {V} {T} {P} it",
    "{PU} {T}, then {V} it {P} {B}",
    "{T} goes {P} {B}",
    "{V} {T} so that it sits {P} {B}",
    "see {T}? {V} it {P} {B}",
    "{T} {P} {B}",
    "first {PU} {T}, then {V} it {P} {B}",
    "using {B} as the base, {V} {T} {P} it",
    "i want {T} {P} {B}",
    "{T} needs to go {P} {B}",
    "find {B}, then {V} {T} {P} it",
    "{V} {T} {P} {B} and let go",
    "there is {T}. {V} it {P} {B}",
    "{T} should end up {P} {B}",
    "with {T} in hand, {V} it {P} {B}",
    "{B} stays where it is; {V} {T} {P} it",
    "{V} {T} until it is {P} {B}",
    "move {T} so it ends up {P} {B}",
    "{T}: {V} it {P} {B}",
    "{PU} {T} then {V} that {P} {B}",
    "{V} {T} right {P} {B}",
    "the goal is {T} {P} {B}",
    "{PU} {T} up and {V} it {P} {B}",
    "leave {B} alone and {V} {T} {P} it",
    "{V} {T} over {P} {B}",
    "i'd like {T} {P} {B}",
    "{T} has to go {P} {B}",
    "could {T} go {P} {B}?",
    "{B} needs {T} {P} it",
    "{PU} {B} and {V} {T} {P} it",
    "{B}: {V} {T} {P} it",
    "{B}. {V} {T} {P} it",
    "{T} -> {P} {B}",
    "{T}. {V} it {P} {B}",
    "{PU} {B}, then {V} {T} {P} it",
    "{T}, {V} it {P} {B}",
    "would be great if {T} ended up {P} {B}",
    "{B} here. {V} {T} {P} it",
    "i need {T} {P} {B}",
    "{V} {T} down {P} {B}",
    "{T} needs to sit {P} {B}",
    "{T} → {P} {B}",
    "{T} --> {P} {B}",
    "{T} -> {V} it {P} {B}",
    "{T} => {P} {B}",
    "{T}, it should be {P} {B}",
    "{T}, you place it {P} {B}",
    "{T}, it goes {P} {B}",
    "{T} should be {P} {B}",
    "what i want is {T} {P} {B}",
    "what i want is for {T} to go {P} {B}",
    "{T} should be placed {P} {B}",
    "{T}, {P} {B}",
    "i mean {T}. {V} it {P} {B}",
    "the one to move is {T}; {V} it {P} {B}",
    "{T} needs to be placed {P} {B}",
    "{T} should be put {P} {B}",
    "{T} {P} {B}, {V} em",
    "{P} {B}, thats where {T} goes",
    "{T}, i need that {P} {B}",
    "{T} {P} {B}, {V} it",
    "{P} {B} is where {T} should end up",
    "{P} {B} is where {T} goes, so {PU} it and {V} it there",
    "so {T}, i need it {P} {B}",
    "{T} {P} {B}, {V} it there",
)
"""Sentence frames: ``{V}`` verb, ``{P}`` preposition, ``{T}`` target, ``{B}`` base, ``{PU}`` a
pickup verb; "it" / "that" refers back to whichever block was named first ("take the bar and put
the cube on it": the bar is the base)."""


def _write_frame(w: _Writer, frame: str, verb: str, prep: str, target: _Ref, base: _Ref) -> None:
    for piece in re.split(r"(\{[A-Z]+\})", frame):
        if piece == "{V}":
            w.add(verb)
        elif piece == "{P}":
            w.add(prep)
        elif piece == "{PU}":
            w.add(w.pick(lx.PICKUP))
        elif piece == "{T}":
            _reference(w, target, "T")
        elif piece == "{B}":
            _reference(w, base, "B")
        elif piece.strip():
            w.add(piece)


def _one_word_noun(w: _Writer, type_: str | None) -> str:
    """A one-word noun for ``type_`` (any block: a generic one) from ``w``'s variety ("box", not
    "block with the hole"): what fits a plural or a possessive."""
    nouns = [n for n in lx.part(lx.NOUNS[type_] if type_ else lx.GENERIC_NOUNS, w.variety) if " " not in n]
    return _pick(nouns, w.rng) if nouns else "block"


def _preamble(w: _Writer, ref: _Ref) -> str:
    """A remark that ``ref`` has look-alikes ("there are two green cubes."): words outside any
    reference."""
    noun = _one_word_noun(w, ref.type)
    color = w.pick(lx.COLOR_WORDS[ref.color]) if ref.color else None
    desc = f"{color} {noun}" if color else noun
    text = w.pick(lx.PREAMBLES)
    if "{C}" in text and color is None:
        text = "there are two {D}s."
    return text.replace("{D}", desc).replace("{C}", color or "")


def _side_complement(w: _Writer, action: str, base: _Ref) -> str:
    """A phrase after the base saying which side of it ({N}: the base's one-word noun)."""
    comp = w.pick(lx.SIDE_COMPLEMENTS[action])
    if "{N}" in comp:
        comp = comp.replace("{N}", "the " + _one_word_noun(w, base.type))
    return comp if comp.startswith("(") else ", " + comp


def _render(w: _Writer) -> tuple[str, dict[str, Span]]:
    """Join the segments (style: case, punctuation, fillers, typos); spans per tag."""
    rng = w.rng
    style = w.style
    words: list[tuple[str, str]] = []
    for text, tag in w.parts:
        if style == "spoken" and tag == "O" and rng.random() < 0.12:
            words.append((_pick(lx.FILLERS, rng), "O"))
        if style in ("typo", "terse") and rng.random() < (0.12 if style == "typo" else 0.04):
            text = _typo(text, rng)
        if style == "terse":
            if text.lower() in lx.SHORTHAND and rng.random() < 0.35:
                text = lx.SHORTHAND[text.lower()]
            elif tag == "O" and text.lower() == "the" and rng.random() < 0.5:  # "to right of", "on top of"
                continue
        words.append((text, tag))
    lower = style in ("spoken", "terse") or rng.random() < 0.3
    out = ""
    spans: dict[str, list[int]] = {}
    for i, (text, tag) in enumerate(words):
        if style in ("spoken", "terse") and rng.random() < 0.8:
            text = text.rstrip(",.;:")
        if lower:
            text = text.lower()
        if not text:
            continue
        if out and not text[0] in ",.;:?!":
            out += " "
        start = len(out)
        out += text
        core = text.rstrip(",.;:?!")
        end = start + (len(core) if core else len(text))
        if tag != "O":
            s = spans.setdefault(tag, [start, end])
            s[0], s[1] = min(s[0], start), max(s[1], end)
    if out and not lower and rng.random() < 0.6:
        out = out[0].upper() + out[1:]
    if style not in ("spoken", "terse") and out and out[-1] not in "?.!":
        out += _pick(("", ".", ".", "!"), rng)
    # a reference span covers its anchor
    full: dict[str, Span] = {}
    for role in ("T", "B"):
        if role in spans:
            s0, e0 = spans[role]
            if role + "A" in spans:
                s0, e0 = min(s0, spans[role + "A"][0]), max(e0, spans[role + "A"][1])
            full[role] = (int(s0), int(e0))
        if role + "A" in spans:
            full[role + "A"] = (spans[role + "A"][0], spans[role + "A"][1])
    return out, full


def _style(rng: np.random.Generator) -> str:
    return str(_pick(("clean", "clean", "clean", "spoken", "terse", "typo"), rng))


def _ref_reading(ref: _Ref, spans: dict[str, Span], role: str) -> RefReading:
    a = ref.anchor
    return RefReading(span=spans[role], color=ref.color, type=ref.type, relation=ref.relation,
                      anchor_color=a.color if a else None, anchor_type=a.type if a else None,
                      anchor_span=spans.get(role + "A"), place=ref.place)


def _operator(rng: np.random.Generator, variety: str) -> OperatorExample:
    w = _Writer(rng, variety, _style(rng))
    action = _pick(ACTIONS, rng)
    t_type, b_type = _types_for(action, rng)
    target = _random_ref(rng, t_type)
    base = _random_ref(rng, b_type, avoid_color=target.color)
    verb, prep = _verb_prep(w, action)
    opening = {"hole_block": _HOLE_WORDS, "slot_block": _SLOT_WORDS}.get(str(base.type))
    if opening is not None and opening.search(prep) and rng.random() < OPENING_NOUN_SHARE:
        base.noun = w.pick(lx.SHAPE_NOUNS)
    side = action in ("front", "back", "left", "right")
    beside = side and rng.random() < BESIDE_SHARE
    if beside:
        prep = w.pick(lx.BESIDE)
    if rng.random() < PURPOSE_SHARE:
        w.add(w.pick(lx.PURPOSES))
    placed = next((r for r in (target, base) if r.place is not None), None)
    if placed is not None and rng.random() < PREAMBLE_SHARE:
        alike = [placed]
        other = base if placed is target else target
        if rng.random() < TWIN_SHARE and other.relation is None:
            other.color, other.type, other.noun, other.kind = placed.color, placed.type, None, placed.kind
            other.place = _pick([p for p in lx.PLACES if p != placed.place], rng)
            alike.append(other)
        w.add(_preamble(w, placed))
        for ref in alike:
            ref.anaphoric = rng.random() < ANAPHORA_SHARE
    if rng.random() < 0.3:
        w.add(w.pick(lx.OPENERS))
    frame = w.pick(FRAMES)
    second = base if frame.index("{T}") < frame.index("{B}") else target
    if (not beside and second.relation is None and second.place is None and not second.anaphoric
            and rng.random() < RELATIVE_SHARE):
        second.relative = True
    _write_frame(w, frame, verb, prep, target, base)
    if base.type is None and not base.anaphoric:  # "into the slot of the red block": the opening says its type
        named = "slot_block" if _SLOT_WORDS.search(prep) else "hole_block" if _HOLE_WORDS.search(prep) else None
        base.type = named
    if beside or (side and rng.random() < CONFIRM_SHARE):
        w.add(_side_complement(w, action, base))
    if rng.random() < EXCLUSION_SHARE:
        _exclusion(w, target if rng.random() < 0.5 else base)
    said = _joining_action(verb, prep, base.type, action) if action in ("insert", "combine") else action
    if rng.random() < 0.15:
        w.add(w.pick(lx.CLOSERS))
    text, spans = _render(w)
    return OperatorExample(text, Reading(said, _ref_reading(target, spans, "T"), _ref_reading(base, spans, "B")),
                           "operator")


def _negative(rng: np.random.Generator, variety: str) -> OperatorExample:
    kind = str(_pick(("question", "chatter", "unsupported", "unsupported", "nonsense", "destination"), rng))
    w = _Writer(rng, variety, _style(rng))

    def ref_text() -> str:
        sub = _Writer(rng, variety, "clean")
        _reference(sub, _random_ref(rng, _pick(BLOCK_TYPES, rng), relation_p=0.0), "O")
        return " ".join(p[0] for p in sub.parts)

    if kind == "nonsense":
        if rng.random() < 0.5:
            text = " ".join(_pick(lx.WORDS, rng) for _ in range(int(rng.integers(2, 10))))
        else:
            letters = "abcdefghijklmnopqrstuvwxyz;,. "
            text = "".join(_pick(letters, rng) for _ in range(int(rng.integers(3, 30)))).strip() or "asdf"
        return OperatorExample(text, Reading(None), kind)
    if kind == "chatter":
        w.add(w.pick(lx.CHATTER))
    else:
        if kind == "question":
            frame = w.pick(lx.QUESTIONS)
        elif kind == "unsupported":
            frame = w.pick(lx.UNSUPPORTED)
        else:
            frame = f"{w.pick(lx.VERBS['side'] + lx.VERBS['stack'])} {{T}} {w.pick(('on', 'onto', 'into', 'in', 'next to'))} {w.pick(lx.DESTINATIONS)}"
        if kind != "question" and rng.random() < 0.3:
            w.add(w.pick(lx.OPENERS))
        for piece in re.split(r"(\{[A-Z]\})", frame):
            if piece in ("{T}", "{B}"):
                w.add(ref_text())
            elif piece == "{R}":
                w.add(w.pick(lx.RELATION_WORDS[_pick(("left", "right", "front", "behind"), rng)]))
            elif piece.strip():
                w.add(piece)
    text, _ = _render(w)
    return OperatorExample(text or "hmm", Reading(None), kind)


def _template(rng: np.random.Generator, variety: str) -> OperatorExample:
    from cell.core.language.instruction import generate_instruction
    from cell.core.language.referring import RELATION_WORDS
    from cell.core.language.scene import SceneBlock

    n = int(rng.integers(2, 7))
    blocks = [SceneBlock(i + 1, _pick(BLOCK_TYPES, rng), _pick(list(COLORS), rng),
                         (float(rng.uniform(-0.15, 0.15)), float(rng.uniform(-0.1, 0.1)), float(rng.uniform(0.3, 0.5))))
              for i in range(n)]
    action = _pick(ACTIONS, rng)
    split = "train" if variety == "train" else str(_pick(("held_out", "novel"), rng))
    for _ in range(20):
        try:
            ins = generate_instruction(blocks, 1, 2, action, rng, split=split)
            break
        except Exception:  # noqa: BLE001 - NoUniqueReferenceError: a scene that cannot say it; draw another
            blocks = [SceneBlock(b.id, b.type, _pick(list(COLORS), rng), b.position_cam) for b in blocks]
    else:
        return _operator(rng, variety)

    def reading(expr, span: Span) -> RefReading:  # type: ignore[no-untyped-def]
        rel = expr.relation
        anchor_span = None
        if rel is not None:
            words = RELATION_WORDS[rel.kind]
            i = ins.text.lower().find(" " + words + " ", span[0], span[1])
            if i >= 0:
                anchor_span = (i + len(words) + 2, span[1])
        return RefReading(span=span, color=expr.color, type=expr.type, relation=rel.kind if rel else None,
                          anchor_color=rel.anchor.color if rel else None, anchor_type=rel.anchor.type if rel else None,
                          anchor_span=anchor_span)

    return OperatorExample(ins.text, Reading(action, reading(ins.target_expression, ins.target_span),
                                             reading(ins.base_expression, ins.base_span)), "template")


def generate_operator_example(rng: np.random.Generator, variety: str = "train") -> OperatorExample:
    """One instruction and its meaning (see the module docstring). ``variety``: ``"train"``
    (training words and frames only) or ``"held_out"`` (words and frames kept out of training,
    where a list has them). The output depends only on ``variety`` and the state of ``rng``."""
    lx.check_variety(variety)
    r = rng.random()
    if r < NEGATIVE_SHARE:
        return _negative(rng, variety)
    if r < NEGATIVE_SHARE + TEMPLATE_SHARE:
        return _template(rng, variety)
    return _operator(rng, variety)


def generate_operator_examples(n: int, seed: int, variety: str = "train") -> list[OperatorExample]:
    """``n`` examples from ``np.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    return [generate_operator_example(rng, variety) for _ in range(n)]


__all__ = ["TAGS", "OperatorExample", "Reading", "RefReading", "generate_operator_example",
           "generate_operator_examples"]

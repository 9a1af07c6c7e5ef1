"""Sentence templates: grammatical frames around the action phrasing and the two references.

A template pattern has the slots ``{verb}``, ``{obj1}`` (target), ``{prep}`` and ``{obj2}``
(base); :func:`fill` substitutes them and returns the character spans of the two references.
Every template belongs to one split (:data:`SPLITS`): ``"train"``, ``"held_out"`` (politeness,
fronted prepositional phrase, participle frame) or ``"novel"`` (fresh frames: "first … and after
that", "see …? Now", a participial base, "why don't you …?", a condition, a purpose clause,
a trailing "for me, please", "now let's"), written to measure generalisation to sentence
structures no grounding model was built or tuned on. Only ``"train"`` templates ever appear in
the ``"train"`` split.
"""

from __future__ import annotations

import string
from dataclasses import dataclass

from cell.core.errors import ValidationError
from cell.core.language.errors import UnknownSplitError, UnknownTemplateError

SPLITS: tuple[str, ...] = ("train", "held_out", "novel")
"""The language splits: training material, held-out phrasings and templates, novel templates."""

Span = tuple[int, int]


def check_split(split: str) -> str:
    """Return ``split`` if it is one of :data:`SPLITS`, else raise :class:`UnknownSplitError`."""
    if split not in SPLITS:
        raise UnknownSplitError(f"unknown split {split!r}; known: {', '.join(SPLITS)}",
                                field="split", value=split)
    return split


@dataclass(frozen=True)
class Template:
    """A sentence frame with a stable ``id``; ``pattern`` uses ``{verb} {obj1} {prep} {obj2}``.

    ``split`` is the split the template belongs to (one of :data:`SPLITS`). ``held_out`` is
    kept for backwards compatibility: ``Template(id, pattern, held_out=True)`` is a
    ``"held_out"`` template, and after construction ``held_out`` is True exactly when the
    template is kept out of training (``split != "train"``). Raises
    :class:`~cell.core.language.errors.UnknownSplitError` for an unknown split and
    :class:`~cell.core.errors.ValidationError` for ``held_out=True`` with ``split="train"``.
    """

    id: str
    pattern: str
    held_out: bool = False
    split: str | None = None  # None: "held_out" if held_out else "train"; always a str once built

    def __post_init__(self) -> None:
        split = self.split if self.split is not None else ("held_out" if self.held_out else "train")
        check_split(split)
        if self.held_out and split == "train":
            raise ValidationError(f"template {self.id!r}: held_out=True contradicts split='train'",
                                  field="held_out", value=self.held_out)
        object.__setattr__(self, "split", split)
        object.__setattr__(self, "held_out", split != "train")


TEMPLATES: tuple[Template, ...] = (
    Template("verb_obj_prep_obj", "{verb} {obj1} {prep} {obj2}"),
    Template("grab_and_verb_it", "grab {obj1} and {verb} it {prep} {obj2}"),
    Template("pick_up_then_verb_it", "pick up {obj1}, then {verb} it {prep} {obj2}"),
    Template("base_first", "{obj2} is the base: {verb} {obj1} {prep} it"),
    Template("take_and_verb_it", "take {obj1} and {verb} it {prep} {obj2}"),
    Template("i_want_you_to", "I want you to {verb} {obj1} {prep} {obj2}"),
    Template("find_base_then", "find {obj2}, then {verb} {obj1} {prep} it"),
    Template("target_is", "the target is {obj1}; {verb} it {prep} {obj2}"),
    # --- held out ---
    Template("could_you_please", "could you please {verb} {obj1} {prep} {obj2}?", held_out=True),
    Template("prep_first", "{prep} {obj2}, {verb} {obj1}", held_out=True),
    Template("with_in_hand", "with {obj1} in hand, {verb} it {prep} {obj2}", held_out=True),
    # --- novel: frames absent from train and held_out, for an honest generalisation test ---
    Template("first_lift_after_that", "first lift {obj1}, and after that {verb} it {prep} {obj2}", split="novel"),
    Template("see_it_now", "see {obj1}? Now {verb} it {prep} {obj2}", split="novel"),
    Template("keeping_base_still", "keeping {obj2} still, {verb} {obj1} {prep} it", split="novel"),
    Template("why_dont_you", "why don't you {verb} {obj1} {prep} {obj2}?", split="novel"),
    Template("if_you_can_reach", "if you can reach {obj1}, {verb} it {prep} {obj2}", split="novel"),
    Template("to_complete_assembly", "to complete the assembly, {verb} {obj1} {prep} {obj2}", split="novel"),
    Template("for_me_please", "{verb} {obj1} {prep} {obj2} for me, please", split="novel"),
    Template("now_lets", "now let's {verb} {obj1} {prep} {obj2}", split="novel"),
)
"""All templates: training ones first, then held-out, then novel ones."""

TEMPLATE_SPLITS: dict[str, tuple[str, ...]] = {s: tuple(t.id for t in TEMPLATES if t.split == s) for s in SPLITS}
"""Template ids of each split."""

_BY_ID: dict[str, Template] = {t.id: t for t in TEMPLATES}
assert len(_BY_ID) == len(TEMPLATES), "template ids must be unique"


def get_template(template_id: str) -> Template:
    """The template with this id; raises :class:`UnknownTemplateError`."""
    try:
        return _BY_ID[template_id]
    except KeyError:
        raise UnknownTemplateError(f"unknown template {template_id!r}; known: {', '.join(_BY_ID)}",
                                   field="template_id", value=template_id) from None


def templates_for(split: str) -> tuple[Template, ...]:
    """The templates of ``split``."""
    return tuple(_BY_ID[i] for i in TEMPLATE_SPLITS[check_split(split)])


def fill(template: Template, *, verb: str, prep: str, obj1: str, obj2: str) -> tuple[str, Span, Span]:
    """Substitute the slots; return ``(text, obj1_span, obj2_span)``.

    Spans are ``(start, end)`` character offsets into ``text``, end exclusive.
    """
    values = {"verb": verb, "prep": prep, "obj1": obj1, "obj2": obj2}
    parts: list[str] = []
    spans: dict[str, Span] = {}
    pos = 0
    for literal, field, _spec, _conv in string.Formatter().parse(template.pattern):
        parts.append(literal)
        pos += len(literal)
        if field is None:
            continue
        value = values[field]
        if field in ("obj1", "obj2"):
            spans[field] = (pos, pos + len(value))
        parts.append(value)
        pos += len(value)
    return "".join(parts), spans["obj1"], spans["obj2"]

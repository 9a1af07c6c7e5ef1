"""Sentence templates: grammatical frames around the action phrasing and the two references.

A template pattern has the slots ``{verb}``, ``{obj1}`` (target), ``{prep}`` and ``{obj2}``
(base); :func:`fill` substitutes them and returns the character spans of the two references.
Held-out templates (politeness, fronted prepositional phrase, participle frame) never appear in
the ``"train"`` split.
"""

from __future__ import annotations

import string
from dataclasses import dataclass

from cell.core.language.errors import UnknownSplitError, UnknownTemplateError

SPLITS: tuple[str, ...] = ("train", "held_out")

Span = tuple[int, int]


@dataclass(frozen=True)
class Template:
    """A sentence frame with a stable ``id``; ``pattern`` uses ``{verb} {obj1} {prep} {obj2}``."""

    id: str
    pattern: str
    held_out: bool = False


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
)
"""All templates, training ones first."""

TEMPLATE_SPLITS: dict[str, tuple[str, ...]] = {
    "train": tuple(t.id for t in TEMPLATES if not t.held_out),
    "held_out": tuple(t.id for t in TEMPLATES if t.held_out),
}
"""Template ids of each split."""

_BY_ID: dict[str, Template] = {t.id: t for t in TEMPLATES}
assert len(_BY_ID) == len(TEMPLATES), "template ids must be unique"


def check_split(split: str) -> str:
    """Return ``split`` if it is ``"train"`` or ``"held_out"``, else raise :class:`UnknownSplitError`."""
    if split not in SPLITS:
        raise UnknownSplitError(f"unknown split {split!r}; known: {', '.join(SPLITS)}",
                                field="split", value=split)
    return split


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

"""Read an instruction: the action it asks for and its target and base references.

:class:`InstructionReader` runs the frozen text encoder and the trained :class:`~.model.ReaderNet`
(``cell train reader``; weights ``core/reader/weights/reader.safetensors``, model card
``core/reader/weights/MODEL_CARD.md``). Decoding: each role's reference is the contiguous run of
tokens with the largest summed probability of that role (:func:`~.decode.best_run`), widened to
whole words. It has an anchor only when the relation head, over the whole reference, names a
relation; the anchor is then the run inside it, after its first token, most likely tagged as
the anchor. Colour, type, relation and place are the attribute heads' classes over those tokens. Nothing here looks words up in a
table: a verb, noun or colour word the reader has never seen is read by what the language model
makes of it in its sentence.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import structlog

from cell.core.errors import InstructionError, WeightsError
from cell.core.reader.decode import best_run, char_span
from cell.core.reader.labels import (ACTION_CLASSES, COLOR_CLASSES, PLACE_CLASSES, RELATION_CLASSES, ROLE_TAGS,
                                     TYPE_CLASSES)

log = structlog.get_logger(__name__)

DEFAULT_READER_WEIGHTS = Path(__file__).parent / "weights" / "reader.safetensors"
MAX_TOKENS: int = 128
"""Longest instruction read, in tokens with the special ones (a longer one is refused)."""
MIN_REQUEST_P: float = 0.5
"""An instruction is an assembly request when the action head gives ``none`` less than this."""


class NotAnInstruction(InstructionError):
    """The text asks for no assembly the cell can do: a question, a remark, an unsupported
    action, nonsense, or a request that names fewer than two blocks."""


@dataclass(frozen=True)
class ReadReference:
    """One reference as read: character ``span`` of the text, ``color`` / ``type`` named
    (None: not named), ``relation`` to an anchor (None: none) whose ``anchor_color`` /
    ``anchor_type`` are named, ``anchor_span``; ``p_span``: mean role probability over its
    tokens; ``place``: where in the picture it says the block is (a class of
    :data:`~cell.core.reader.labels.PLACE_CLASSES`, None: not said)."""

    span: tuple[int, int]
    color: str | None
    type: str | None
    relation: str | None
    anchor_color: str | None
    anchor_type: str | None
    anchor_span: tuple[int, int] | None
    p_span: float
    place: str | None = None

    def phrase(self, text: str) -> str:
        """The reference's words in ``text``."""
        return text[self.span[0]:self.span[1]]


@dataclass(frozen=True)
class ReadInstruction:
    """What an instruction asks: ``action`` (None: no assembly request), its probability
    ``p_action``, the probability ``p_none`` that it is no request, and the references."""

    text: str
    action: str | None
    p_action: float
    p_none: float
    target: ReadReference | None
    base: ReadReference | None

    @property
    def is_request(self) -> bool:
        """An assembly request naming two blocks."""
        return self.action is not None and self.target is not None and self.base is not None

    def require(self) -> "ReadInstruction":
        """``self`` when it is a request, else raise :class:`NotAnInstruction` saying why."""
        if self.action is None:
            raise NotAnInstruction(f"{self.text!r} asks for no assembly the cell can do (a question, a remark, an "
                                   f"unsupported action or no sentence; p = {self.p_none:.2f}): say which block goes "
                                   f"where, e.g. 'put the red peg into the blue block with the hole'")
        if self.target is None or self.base is None:
            missing = "the block to move" if self.target is None else "the block to assemble it to"
            raise NotAnInstruction(f"{self.text!r} does not say {missing}")
        return self


def _cls(classes: tuple[str, ...], logits: np.ndarray) -> str | None:
    c = classes[int(np.argmax(logits))]
    return None if c == "none" else c


def read_batch(net: Any, features: Any, mask: Any, offsets: np.ndarray, texts: list[str]) -> list[ReadInstruction]:
    """Readings of a padded batch (``features`` B×L×D, ``mask`` B×L, ``offsets`` B×L×2)."""
    import torch

    from cell.core.reader.model import mean_pool

    with torch.no_grad():
        out = net(features, mask)
        ptag = out["tags"].softmax(-1).numpy()
        pact = out["action"].softmax(-1).numpy()
        h = out["h"]
        B, L = mask.shape
        parts: list[tuple[int, str, np.ndarray, np.ndarray]] = []
        spans: list[dict[str, Any]] = []
        for b in range(B):
            valid = mask[b].numpy() & (offsets[b, :, 1] > offsets[b, :, 0])
            found: dict[str, Any] = {}
            order = sorted(ROLE_TAGS, key=lambda r: -float(ptag[b][:, list(ROLE_TAGS[r])].sum(1).max()))
            taken = np.zeros(L, bool)
            for role in order:
                tag, atag = ROLE_TAGS[role]
                score = ptag[b][:, tag] + ptag[b][:, atag] - 0.5
                run = best_run(score, valid & ~taken)
                if run is None:
                    continue
                i, j = run
                whole = np.zeros(L, bool)
                whole[i:j] = True
                taken |= whole
                found[role] = {"run": run, "whole": whole, "p": float((score[i:j] + 0.5).mean())}
            spans.append(found)
        # relation first: a reference has an anchor only when its relation head names a relation
        whole_refs = [(b, role, f["whole"]) for b, found in enumerate(spans) for role, f in found.items()]
        related: set[tuple[int, str]] = set()
        if whole_refs:
            idx = torch.tensor([w[0] for w in whole_refs])
            wm = torch.from_numpy(np.stack([w[2] for w in whole_refs]))
            rel = net.relation_head(mean_pool(h[idx], wm)).numpy()
            related = {(w[0], w[1]) for w, r in zip(whole_refs, rel) if _cls(RELATION_CLASSES, r) is not None}
        for b, role, whole in whole_refs:
            tag, atag = ROLE_TAGS[role]
            i, j = spans[b][role]["run"]
            anchor = np.zeros(L, bool)
            if (b, role) in related and j - i > 1:
                # the head comes first: an anchor never starts the reference
                inner = best_run((ptag[b][:, atag] - ptag[b][:, tag])[i + 1:j], np.ones(j - i - 1, bool))
                if inner is not None:
                    anchor[i + 1 + inner[0]:i + 1 + inner[1]] = True
            head = whole & ~anchor
            spans[b][role]["anchor"] = anchor
            parts.append((b, role, head, whole))
            if anchor.any():
                parts.append((b, role + "_anchor", anchor, whole))
        attrs: dict[tuple[int, str], dict[str, np.ndarray]] = {}
        if parts:
            idx = torch.tensor([p[0] for p in parts])
            part = torch.from_numpy(np.stack([p[2] for p in parts]))
            wholes = torch.from_numpy(np.stack([p[3] for p in parts]))
            a = net.attributes(h[idx], part, wholes)
            for k, p in enumerate(parts):
                attrs[(p[0], p[1])] = {n: v[k].numpy() for n, v in a.items()}
    readings = []
    for b, text in enumerate(texts):
        refs: dict[str, ReadReference | None] = {"target": None, "base": None}
        for role, f in spans[b].items():
            i, j = f["run"]
            at = attrs[(b, role)]
            relation = _cls(RELATION_CLASSES, at["relation"])
            an = attrs.get((b, role + "_anchor"))
            anchor_span = None
            if an is not None and relation is not None:
                ai = np.flatnonzero(f["anchor"])
                anchor_span = char_span(offsets[b], int(ai[0]), int(ai[-1]) + 1, text)
            refs[role] = ReadReference(
                span=char_span(offsets[b], i, j, text), color=_cls(COLOR_CLASSES, at["color"]),
                type=_cls(TYPE_CLASSES, at["type"]), relation=relation if anchor_span is not None else None,
                anchor_color=_cls(COLOR_CLASSES, an["color"]) if an is not None and anchor_span is not None else None,
                anchor_type=_cls(TYPE_CLASSES, an["type"]) if an is not None and anchor_span is not None else None,
                anchor_span=anchor_span, p_span=f["p"], place=_cls(PLACE_CLASSES, at["place"]))
        k = int(np.argmax(pact[b]))
        p_none = float(pact[b][ACTION_CLASSES.index("none")])
        action = ACTION_CLASSES[k] if p_none < MIN_REQUEST_P else None
        if action == "none":
            k = int(np.argmax(pact[b][:-1]))
            action = ACTION_CLASSES[k]
        readings.append(ReadInstruction(text, action, float(pact[b][k]), p_none, refs["target"], refs["base"]))
    return readings


def load_reader_net(path: str | Path = DEFAULT_READER_WEIGHTS) -> tuple[Any, dict[str, str]]:
    """(:class:`~.model.ReaderNet` in eval mode, metadata) from safetensors written by
    ``cell train reader``; :class:`WeightsError` for a missing, corrupt or foreign file."""
    from cell.core.reader.model import ReaderNet, ReaderNetConfig
    from cell.core.weights import load_verified

    path = Path(path)
    state, meta = load_verified(path, "instruction reader", "cell train reader")
    if "net_config" not in meta:
        raise WeightsError(f"{path} is no instruction reader (no net_config in its metadata)")
    net = ReaderNet(ReaderNetConfig(**json.loads(meta["net_config"])))
    try:
        net.load_state_dict(state)
    except (RuntimeError, KeyError) as exc:
        raise WeightsError(f"{path} is no instruction reader: {exc}") from None
    net.eval()
    return net, meta


class InstructionReader:
    """Text → :class:`ReadInstruction` (see the module docstring). ``weights``: a file written
    by ``cell train reader``; ``text_model``: must be the one it was trained with."""

    def __init__(self, weights: str | Path | None = None, text_model: str | None = None) -> None:
        self.weights = Path(weights) if weights else DEFAULT_READER_WEIGHTS
        self.text_model = text_model
        self._net: Any = None

    def load(self) -> "InstructionReader":
        """Load the network and the text encoder (idempotent)."""
        if self._net is not None:
            return self
        from cell.core.errors import ConfigError
        from cell.core.text.encoder import TextEncoder, TextEncoderConfig

        net, meta = load_reader_net(self.weights)
        trained = meta.get("text_model", "minilm")
        if self.text_model is not None and self.text_model != trained:
            raise ConfigError(f"reader weights {self.weights} were trained with text model {trained!r}, "
                              f"not {self.text_model!r}")
        self.encoder = TextEncoder(TextEncoderConfig(model=trained, max_tokens=int(meta.get("max_tokens", MAX_TOKENS)))).load()
        self._net = net
        log.debug("instruction reader ready", weights=str(self.weights))
        return self

    def read(self, text: str) -> ReadInstruction:
        """Read one instruction. Raises :class:`InstructionError` for an empty text or one
        longer than the reader's token limit."""
        if not isinstance(text, str) or not text.strip():
            raise InstructionError("the instruction is empty")
        self.load()
        tf = self.encoder.encode([text])
        return read_batch(self._net, tf.features, tf.mask, tf.offsets, [text])[0]


_DEFAULT: InstructionReader | None = None


def default_reader() -> InstructionReader:
    """The shipped reader, loaded once per process."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = InstructionReader().load()
    return _DEFAULT

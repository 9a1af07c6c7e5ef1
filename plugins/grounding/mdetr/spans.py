"""The role tagger decoded over the instruction's mentions (a deviation from MDETR, docs/mdetr.md).

The per-token role tagger (:mod:`cell.plugins.grounding.mdetr.roles`) labels each token other /
target / base independently, so its argmax can cut a phrase ("…violet channel" without "block"),
run a relational phrase into the action's preposition ("the key in front of the navy block" read
as one phrase of "place it in front of the key…"), or give one phrase's tokens to both roles.
Here the tagging is *constrained*: the target and the base must each be one whole mention the
block vocabulary reads (:func:`cell.core.language.mentions.find_mentions`), the two distinct and
not overlapping; among those pairs the one the tagger finds most likely wins,

    log L(t, b) = Σ_{j∈t} log p_j(target) + Σ_{j∈b} log p_j(base) + Σ_{j∉t∪b} log p_j(other),

plus :data:`CUE_WEIGHT` for each mention in a position the action's phrasing gives it: right after
the action's preposition → base ("… into the red cube", "onto the red cube, …"), right after its
verb → target ("lower the peg …"). The phrasing comes from the rule matcher
(:func:`cell.core.language.match_action`) found in the text *outside* the pair's two mentions
(:func:`phrasing_outside`: a relation inside a reference is no action), so this cue knows the
vocabulary of verbs and prepositions, not sentence frames. With fewer than two mentions (free
text the vocabulary does not cover) the tagger's own labels stand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from torch import Tensor

from cell.core.language.mentions import Mention, find_mentions, governed_by

CUE_WEIGHT: float = 50.0
"""Log-likelihood bonus of a mention in its phrasing's role position (nats)."""


@dataclass(frozen=True)
class DecodedRoles:
    """The mentions chosen as the target and the base phrase."""

    target: Mention
    base: Mention


def _token_sets(offsets: np.ndarray, text_mask: Tensor, mentions: list[Mention]) -> list[np.ndarray]:
    L = int(text_mask.shape[0])
    valid = [j for j in range(min(L, len(offsets))) if bool(text_mask[j]) and offsets[j][1] > offsets[j][0]]
    return [np.array([j for j in valid if offsets[j][0] >= m.start and offsets[j][1] <= m.end], int) for m in mentions]


def mask_mentions(text: str, spans: list[tuple[int, int]]) -> str:
    """``text`` with the characters of ``spans`` replaced by ``x`` (same length): what is left is
    the sentence frame around the references."""
    chars = list(text)
    for s, e in spans:
        chars[s:e] = "x" * (e - s)
    return "".join(chars)


def phrasing_outside(text: str, spans: list[tuple[int, int]]):  # type: ignore[no-untyped-def]
    """The action phrasing (:func:`cell.core.language.match_action`) found in ``text`` outside the
    reference ``spans`` — "put the cube in front of the bar upon the box" with the references
    "the cube in front of the bar" and "the box" says *put … upon* — else anywhere in the text,
    else None."""
    from cell.core.language import match_action

    for t in ((mask_mentions(text, spans), text) if spans else (text,)):
        try:
            return match_action(t)
        except Exception:  # noqa: BLE001 - UnknownPhraseError: try the next, or no phrasing
            continue
    return None


def _cues(text: str, mentions: list[Mention], i: int, k: int) -> tuple[float, float]:
    """Cue of the pair (target ``mentions[i]``, base ``mentions[k]``): target after the verb
    minus after the preposition, base after the preposition minus after the verb, for the
    phrasing found outside the two mentions."""
    t, b = mentions[i], mentions[k]
    phrase = phrasing_outside(text, [(t.start, t.end), (b.start, b.end)])
    if phrase is None:
        return 0.0, 0.0
    v, p = (phrase.verb,), (phrase.prep,)
    return (float(governed_by(text, t, v)) - float(governed_by(text, t, p)),
            float(governed_by(text, b, p)) - float(governed_by(text, b, v)))


def _arguments(ms: list[Mention], i: int, k: int) -> bool:
    """Whether mentions ``i`` and ``k`` can be the action's two arguments: every mention of the
    instruction overlaps one of them (an instruction names its two blocks, nothing else), and
    neither lies inside a longer mention that leaves the other out. In "the cylinder in front of
    the ivory cylinder is the base: place the square block behind it" the nested "the ivory
    cylinder" is the relation's anchor, part of the longer reference; a longer reading that runs
    into the other phrase ("the peg in front of the red block" of "place the peg in front of the
    red block") does not count."""
    t, b = ms[i], ms[k]
    if not all(n.overlaps(t) or n.overlaps(b) for n in ms):
        return False
    for m, other in ((t, b), (b, t)):
        if any(n.start <= m.start and m.end <= n.end and (n.end - n.start) > (m.end - m.start)
               and not n.overlaps(other) for n in ms):
            return False
    return True


def decode_roles(text: str, role_probs: Tensor, text_mask: Tensor, offsets: np.ndarray) -> DecodedRoles | None:
    """The most likely (target, base) pair of mentions of ``text`` under the tagger's token
    probabilities ``role_probs`` (L×3: other, target, base) and the phrasing's cues; None with
    fewer than two mentions or when no mention covers a token. Pairs that can be the action's
    two arguments (:func:`_arguments`) come first."""
    ms = find_mentions(text)
    if len(ms) < 2:
        return None
    logp = np.log(np.clip(role_probs.detach().cpu().numpy().astype(np.float64), 1e-6, 1.0))
    tokens = _token_sets(offsets, text_mask, ms)
    keep = [i for i, t in enumerate(tokens) if len(t)]
    if len(keep) < 2:
        return None
    gain_t = np.array([(logp[t, 1] - logp[t, 0]).sum() if len(t) else -math.inf for t in tokens])
    gain_b = np.array([(logp[t, 2] - logp[t, 0]).sum() if len(t) else -math.inf for t in tokens])
    best: tuple[tuple[bool, float], int, int] | None = None  # ((arguments?, score), i, k)
    for i in keep:
        for k in keep:
            if i != k and not ms[i].overlaps(ms[k]):
                score = float(gain_t[i] + gain_b[k] + CUE_WEIGHT * sum(_cues(text, ms, i, k)))
                key = (_arguments(ms, i, k), score)
                if best is None or key > best[0]:
                    best = (key, i, k)
    return None if best is None else DecodedRoles(ms[best[1]], ms[best[2]])

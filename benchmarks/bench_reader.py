"""The learned instruction reader beside the rule reader it replaces, on the same sentences.

Sentences (none of them trained on): the template language of ``cell datagen`` (the ``train``
phrasings and the ``novel`` frames), and fresh operator-language sentences of the training
variety and of the held-out variety (words and frames kept out of training by construction,
``core/language/lexicon.py``). Per reader: the action right (for a sentence that is no request:
refused), both references' spans right, their meanings (colour, type, relation) right, and all of
it at once; the median time to read one sentence.

The rule reader is the one the grounding stage used before: the action from the (verb,
preposition) table outside the references (``match_action``), references as whole mentions the
block vocabulary reads (``find_mentions``: the two longest that do not overlap; the one after the
verb is the target) and their meanings from ``parse_expression``.

    python benchmarks/bench_reader.py [--n 1000] [--seed 7]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np


def template_examples(n: int, seed: int, split: str):  # type: ignore[no-untyped-def]
    from cell.core.language import operator as op
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        e = op._template(rng, "train" if split == "train" else "held_out")
        if e.source == "template":
            out.append(e)
    return out


def rule_read(text: str):  # type: ignore[no-untyped-def]
    """(action or None, {role: (span, RefExp)})."""
    from cell.core.language.mentions import find_mentions, governed_by
    from cell.plugins.grounding.mdetr.spans import phrasing_outside

    ms = find_mentions(text)
    top = [m for m in ms if not any(n is not m and n.start <= m.start and m.end <= n.end for n in ms)]
    top.sort(key=lambda m: m.start)
    pair = top[:2]
    phrase = phrasing_outside(text, [(m.start, m.end) for m in pair])
    if len(pair) < 2 or phrase is None:
        return None, {}
    a, b = pair
    if governed_by(text, b, (phrase.verb,)) or governed_by(text, a, (phrase.prep,)):
        a, b = b, a
    return phrase.action, {"target": a, "base": b}


def _meaning_ok(expr, want) -> bool:  # type: ignore[no-untyped-def]
    rel = expr.relation
    return (expr.color == want.color and expr.type == want.type and (rel.kind if rel else None) == want.relation
            and (want.relation is None or (rel.anchor.color == want.anchor_color and rel.anchor.type == want.anchor_type)))


def _norm(text: str, span) -> str:  # type: ignore[no-untyped-def]
    return text[span[0]:span[1]].strip(" ,.;:!?").lower()


def score(examples, read) -> dict:  # type: ignore[no-untyped-def]
    c = {"action": 0, "spans": 0, "meanings": 0, "all": 0}
    ms = []
    for e in examples:
        t0 = time.perf_counter()
        action, refs = read(e.text)
        ms.append(1000 * (time.perf_counter() - t0))
        want = e.reading
        if want.action is None:
            ok = action is None
            c["action"] += ok
            c["all"] += ok
            c["spans"] += ok
            c["meanings"] += ok
            continue
        a_ok = action == want.action
        s_ok = all(r in refs and _norm(e.text, refs[r][0]) == _norm(e.text, getattr(want, r).span) for r in ("target", "base"))
        m_ok = all(r in refs and refs[r][1](getattr(want, r)) for r in ("target", "base"))
        c["action"] += a_ok
        c["spans"] += s_ok
        c["meanings"] += m_ok
        c["all"] += a_ok and s_ok and m_ok
    n = len(examples)
    out = {k: round(v / n, 4) for k, v in c.items()}
    out["median_ms"] = round(statistics.median(ms), 2)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--n", type=int, default=1000, help="sentences per set")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--weights", default="", help="reader weights (default: the shipped ones)")
    args = ap.parse_args()
    from cell.core.language.operator import generate_operator_examples
    from cell.core.logs import configure_logging
    from cell.core.reader import InstructionReader

    configure_logging(level="error")
    reader = InstructionReader(args.weights or None).load()

    def learned(text: str):  # type: ignore[no-untyped-def]
        r = reader.read(text)
        if not r.is_request:
            return None, {}
        return r.action, {role: (ref.span, lambda w, ref=ref: (ref.color, ref.type, ref.relation) ==
                                 (w.color, w.type, w.relation) and (w.relation is None or
                                 (ref.anchor_color, ref.anchor_type) == (w.anchor_color, w.anchor_type)))
                          for role, ref in (("target", r.target), ("base", r.base))}

    def rules(text: str):  # type: ignore[no-untyped-def]
        action, refs = rule_read(text)
        return action, {role: ((m.start, m.end), lambda w, m=m: _meaning_ok(m.expr, w)) for role, m in refs.items()}

    sets = {
        "template, train phrasings": template_examples(args.n, args.seed, "train"),
        "template, held-out and novel": template_examples(args.n, args.seed + 1, "novel"),
        "operator, training variety": generate_operator_examples(args.n, 1_000_000 + args.seed, "train"),
        "operator, held-out variety": generate_operator_examples(args.n, 2_000_000 + args.seed, "held_out"),
    }
    rows = {}
    for name, ex in sets.items():
        rows[name] = {"learned reader": score(ex, learned), "rule reader": score(ex, rules)}
    print(json.dumps(rows, indent=1))
    print(f"\n{'set':32s} {'reader':15s} {'action':>7s} {'spans':>7s} {'meaning':>8s} {'all':>7s} {'ms':>6s}")
    for name, r in rows.items():
        for who, m in r.items():
            print(f"{name:32s} {who:15s} {m['action']:7.3f} {m['spans']:7.3f} {m['meanings']:8.3f} {m['all']:7.3f} "
                  f"{m['median_ms']:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

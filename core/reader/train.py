"""``cell train reader``: train the instruction reader on generated operator language.

Data: :func:`cell.core.language.operator.generate_operator_examples` (training variety, ``seed``)
encoded once by the frozen text encoder. Reported, never trained on: fresh examples of the
training variety (``seed + 1``) and of the held-out variety (words and frames kept out of
training by construction, ``seed + 2``). Loss: cross-entropy of the token tags, the action and
each reference's attributes (the gold reference parts pool the tokens during training).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import structlog

from cell.core.language.operator import OperatorExample, generate_operator_examples
from cell.core.reader.labels import (ACTION_CLASSES, IGNORE, ROLE_TAGS, attribute_labels, token_tags)

log = structlog.get_logger(__name__)


class Encoded:
    """Examples with their token features, tags and attribute labels."""

    def __init__(self, examples: Sequence[OperatorExample], encoder: Any, desc: str) -> None:
        from tqdm import tqdm

        from cell.core.text.encoder import encode_batched

        self.examples = list(examples)
        self.texts = [e.text for e in self.examples]
        self.feats: list[np.ndarray] = []
        self.offsets: list[np.ndarray] = []
        for i in tqdm(range(0, len(self.texts), 256), desc=f"encode {desc}", unit="x256"):
            for f, o in encode_batched(encoder, self.texts[i:i + 256], 64):
                self.feats.append(f.astype(np.float16))
                self.offsets.append(o)
        self.tags = [token_tags(o, e) for o, e in zip(self.offsets, self.examples)]
        self.action = np.array([ACTION_CLASSES.index(e.reading.action or "none") for e in self.examples], np.int64)
        self.attrs = {role: np.stack([attribute_labels(getattr(e.reading, role)) for e in self.examples])
                      for role in ROLE_TAGS}

    def __len__(self) -> int:
        return len(self.examples)

    def batch(self, idx: Sequence[int]) -> dict[str, Any]:
        import torch

        L = max(len(self.feats[i]) for i in idx)
        D = self.feats[idx[0]].shape[1]
        f = np.zeros((len(idx), L, D), np.float32)
        m = np.zeros((len(idx), L), bool)
        o = np.zeros((len(idx), L, 2), np.int64)
        t = np.full((len(idx), L), IGNORE, np.int64)
        for k, i in enumerate(idx):
            n = len(self.feats[i])
            f[k, :n], m[k, :n], o[k, :n], t[k, :n] = self.feats[i], True, self.offsets[i], self.tags[i]
        return {"features": torch.from_numpy(f), "mask": torch.from_numpy(m), "offsets": o,
                "tags": torch.from_numpy(t), "action": torch.from_numpy(self.action[list(idx)]),
                "attrs": {r: torch.from_numpy(a[list(idx)]) for r, a in self.attrs.items()},
                "texts": [self.texts[i] for i in idx]}


def _loss(net: Any, b: dict[str, Any]) -> Any:
    import torch
    from torch.nn.functional import cross_entropy

    out = net(b["features"], b["mask"])
    loss = cross_entropy(out["tags"].flatten(0, 1), b["tags"].flatten(), ignore_index=IGNORE)
    loss = loss + cross_entropy(out["action"], b["action"])
    for role, (tag, atag) in ROLE_TAGS.items():
        lab = b["attrs"][role]
        head = b["tags"] == tag
        anchor = b["tags"] == atag
        whole = head | anchor
        has = whole.any(1)
        if not bool(has.any()):
            continue
        a = net.attributes(out["h"], head, whole)
        for k, name in ((0, "color"), (1, "type"), (2, "relation"), (5, "place")):
            loss = loss + cross_entropy(a[name][has], lab[has, k], ignore_index=IGNORE)
        has_a = anchor.any(1) & (lab[:, 3] != IGNORE)
        if bool(has_a.any()):
            an = net.attributes(out["h"], anchor, whole)
            loss = loss + cross_entropy(an["color"][has_a], lab[has_a, 3], ignore_index=IGNORE)
            loss = loss + cross_entropy(an["type"][has_a], lab[has_a, 4], ignore_index=IGNORE)
    return loss if isinstance(loss, torch.Tensor) else torch.tensor(loss)


def _same_ref(got: Any, want: Any, text: str) -> tuple[bool, bool]:
    """(span right, meaning right) of a read reference against the generator's."""
    if got is None or want is None:
        return got is None and want is None, got is None and want is None
    span_ok = text[got.span[0]:got.span[1]].strip(" ,.;:!?").lower() == text[want.span[0]:want.span[1]].strip(" ,.;:!?").lower()
    meaning_ok = (got.color == want.color and got.type == want.type and got.relation == want.relation
                  and got.place == want.place
                  and (want.relation is None or (got.anchor_color == want.anchor_color
                                                 and got.anchor_type == want.anchor_type)))
    return span_ok, meaning_ok


def evaluate(net: Any, data: Encoded, batch_size: int = 256) -> dict[str, float]:
    """Fractions right on ``data``: action (``none`` for no request), each role's span and
    meaning, and everything at once; refusal of non-requests and false refusal of requests."""
    from cell.core.reader.reader import read_batch

    net.eval()
    n = len(data)
    c = {"action": 0, "target_span": 0, "base_span": 0, "target_meaning": 0, "base_meaning": 0, "all": 0}
    req = nonreq = refused_non = refused_req = 0
    for s in range(0, n, batch_size):
        idx = list(range(s, min(n, s + batch_size)))
        b = data.batch(idx)
        for k, r in enumerate(read_batch(net, b["features"], b["mask"], b["offsets"], b["texts"])):
            want = data.examples[idx[k]].reading
            is_req = want.action is not None
            req += is_req
            nonreq += not is_req
            if is_req:
                refused_req += not r.is_request
            else:
                refused_non += not r.is_request
            ok_a = r.action == want.action if is_req else not r.is_request
            c["action"] += ok_a
            if not is_req:
                c["all"] += ok_a
                continue
            ts, tm = _same_ref(r.target, want.target, r.text)
            bs, bm = _same_ref(r.base, want.base, r.text)
            c["target_span"] += ts
            c["base_span"] += bs
            c["target_meaning"] += tm
            c["base_meaning"] += bm
            c["all"] += ok_a and ts and bs and tm and bm
    out = {k: v / max(1, (n if k in ("action", "all") else req)) for k, v in c.items()}
    out["refused_nonrequests"] = refused_non / max(1, nonreq)
    out["false_refusals"] = refused_req / max(1, req)
    return {k: round(float(v), 4) for k, v in out.items()}


def train_reader(out: str | Path, *, examples: int = 40000, seed: int = 0, epochs: int = 8, batch_size: int = 128,
                 lr: float = 1e-3, val_examples: int = 2000, text_model: str = "minilm",
                 max_tokens: int = 128, init: str | Path | None = None) -> dict[str, Any]:
    """Train the reader, write ``out`` (safetensors with the training record in its metadata)
    and return the metrics. ``init``: reader weights to start from (fine-tuning on the
    generator's current sentences); their network configuration and text model are kept, and
    raise :class:`~cell.core.errors.WeightsError` if they do not match ``text_model``."""
    import torch
    from safetensors.torch import save_file
    from tqdm import tqdm

    from cell.core.reader.model import ReaderNet, ReaderNetConfig
    from cell.core.text.encoder import TextEncoder, TextEncoderConfig
    from cell.core.weights import DIGEST_KEY, source_commit, tensor_digest

    t0 = time.perf_counter()
    torch.manual_seed(seed)
    if init is not None:
        from cell.core.errors import WeightsError
        from cell.core.reader.reader import load_reader_net

        net, init_meta = load_reader_net(init)
        if init_meta.get("text_model", "minilm") != text_model:
            raise WeightsError(f"{init} was trained on text model {init_meta.get('text_model')!r}, not {text_model!r}")
    enc = TextEncoder(TextEncoderConfig(model=text_model, max_tokens=max_tokens)).load()
    train = Encoded(generate_operator_examples(examples, seed, "train"), enc, "train")
    val = Encoded(generate_operator_examples(val_examples, seed + 1, "train"), enc, "val")
    held = Encoded(generate_operator_examples(val_examples, seed + 2, "held_out"), enc, "held-out")
    if init is not None:
        cfg = net.cfg
        if cfg.text_dim != enc.dim:
            raise WeightsError(f"{init} takes {cfg.text_dim}-d text features; the encoder gives {enc.dim}")
    else:
        cfg = ReaderNetConfig(text_dim=enc.dim)
        net = ReaderNet(cfg)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=0.01)
    steps_per = (len(train) + batch_size - 1) // batch_size
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=epochs * steps_per,
                                                pct_start=max(0.1, 2.0 / (epochs * steps_per)))
    g = np.random.default_rng(seed)
    bar = tqdm(total=epochs * steps_per, desc="train reader", unit="step")
    history = []
    for ep in range(epochs):
        net.train()
        perm = g.permutation(len(train))
        total = 0.0
        for s in range(0, len(train), batch_size):
            loss = _loss(net, train.batch(perm[s:s + batch_size].tolist()))
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            sched.step()
            value = float(loss.detach())
            total += value
            bar.update(1)
            bar.set_postfix(loss=f"{value:.3f}")
        m = evaluate(net, val)
        history.append({"epoch": ep + 1, "loss": round(total / steps_per, 4), "val_all": m["all"]})
        log.info("reader epoch", **history[-1])
    bar.close()
    metrics = {"val_train_variety": evaluate(net, val), "val_held_out_variety": evaluate(net, held),
               "history": history, "seconds": round(time.perf_counter() - t0, 1)}
    state = {k: v.contiguous() for k, v in net.state_dict().items()}
    meta = {DIGEST_KEY: tensor_digest(state), "net_config": json.dumps(cfg.to_dict()), "text_model": text_model,
            "max_tokens": str(max_tokens), "examples": str(examples), "seed": str(seed), "epochs": str(epochs),
            "commit": source_commit(), "metrics": json.dumps(metrics)}
    if init is not None:
        meta["init"] = init_meta.get(DIGEST_KEY, "")
        meta["init_record"] = json.dumps({k: init_meta.get(k, "") for k in ("examples", "seed", "epochs", "commit")})
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    save_file(state, str(out), metadata=meta)
    return metrics

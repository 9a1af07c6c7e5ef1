"""Adapter from the ``cell datagen`` grounding files to training / evaluation batches.

Reads ``DIR/grounding_<split>.json`` (COCO + MDETR refexp extensions, see
:mod:`cell.core.datagen.coco`); when a split is still being generated, the per-shard
``scene_grounding.json`` files present are merged instead. Images are decoded once, resized to
the network input size and kept in memory as uint8; captions are encoded once by the frozen
text encoder (float16 in memory). Nothing is written into the data folder.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np
import structlog

from cell.core.errors import UsageError

log = structlog.get_logger(__name__)

ROLE_TAGS = {"other": 0, "target": 1, "base": 2}


@dataclass
class GroundingExample:
    """One image + instruction. Boxes are xyxy pixels of the original ``width``×``height``
    image; ``spans`` maps role → [start, end) character span of its phrase."""

    image_id: int
    path: Path
    width: int
    height: int
    caption: str
    action: str | None
    template_id: str | None
    boxes: dict[str, np.ndarray]
    spans: dict[str, tuple[int, int]]
    all_boxes: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)


def _xywh_to_xyxy(b: Sequence[float]) -> np.ndarray:
    x, y, w, h = (float(v) for v in b)
    return np.array([x, y, x + w, y + h], np.float32)


def find_grounding_file(root: Path) -> list[Path]:
    """The per-shard ``scene_grounding.json`` files of ``root`` (the source of truth while a
    split is being generated or resumed), else its merged ``grounding_<split>.json``."""
    shards = sorted(root.glob("*/*/scene_grounding.json"))
    if shards:
        return shards
    merged = sorted(root.glob("grounding_*.json"))
    if merged:
        return merged
    raise UsageError(f"{root} has no grounding_<split>.json nor shard scene_grounding.json files "
                     f"(make one with `cell datagen`)")


ID_STRIDE = 10_000_000
"""Image ids of the k-th folder of :func:`load_examples_from` are offset by k × this, so the
folders' ids (each counting from 0) stay distinct."""


def data_roots(spec: str | Path) -> list[Path]:
    """The folders of a ``--data`` value: one folder, or several joined by commas."""
    parts = [p.strip() for p in str(spec).split(",") if p.strip()]
    if not parts:
        raise UsageError("no data folder given")
    return [Path(p) for p in parts]


def load_examples_from(spec: str | Path, *, limit: int = 0) -> list[GroundingExample]:
    """:func:`load_examples` of every folder of ``spec`` (:func:`data_roots`), concatenated, the
    k-th folder's image ids offset by k × :data:`ID_STRIDE`; ``limit``: first N images overall."""
    out: list[GroundingExample] = []
    for k, root in enumerate(data_roots(spec)):
        exs = load_examples(root)
        out += [dataclasses.replace(e, image_id=e.image_id + k * ID_STRIDE) for e in exs] if k else exs
        if limit and len(out) >= limit:
            return out[:limit]
    return out


def load_examples(root: str | Path, *, limit: int = 0) -> list[GroundingExample]:
    """Parse the grounding annotations of ``root`` (images are not read). Images whose target
    or base block has no visible box are skipped."""
    root = Path(root)
    images: list[dict[str, Any]] = []
    anns: list[dict[str, Any]] = []
    for f in find_grounding_file(root):
        d = json.loads(f.read_text())
        images += d["images"]
        anns += d["annotations"]
    by_img: dict[int, list[dict[str, Any]]] = {}
    for a in anns:
        by_img.setdefault(int(a["image_id"]), []).append(a)
    out: list[GroundingExample] = []
    skipped = 0
    for im in sorted(images, key=lambda r: r["id"]):
        rows = by_img.get(int(im["id"]), [])
        boxes: dict[str, np.ndarray] = {}
        spans: dict[str, tuple[int, int]] = {}
        for a in rows:
            if a.get("role") in ("target", "base"):
                boxes[a["role"]] = _xywh_to_xyxy(a["bbox"])
                if a.get("tokens_positive"):
                    s = a["tokens_positive"][0]
                    spans[a["role"]] = (int(s[0]), int(s[1]))
        tpe = im.get("tokens_positive_eval") or [None, None]
        for role, s in zip(("target", "base"), tpe):
            if role not in spans and s:
                spans[role] = (int(s[0]), int(s[1]))
        if "target" not in boxes or "base" not in boxes or len(spans) < 2:
            skipped += 1
            continue
        allb = np.stack([_xywh_to_xyxy(a["bbox"]) for a in rows]).astype(np.float32)
        out.append(GroundingExample(int(im["id"]), root / im["file_name"], int(im["width"]), int(im["height"]),
                                    im["caption"], im.get("action"), im.get("template_id"), boxes, spans, allb,
                                    {"target_block_id": im.get("target_block_id"),
                                     "base_block_id": im.get("base_block_id"), "K": im.get("K"),
                                     "colors": sorted({str(a.get("color")) for a in rows if a.get("color")})}))
        if limit and len(out) >= limit:
            break
    if skipped:
        log.info("skipped images without visible target/base", skipped=skipped)
    return out


def read_resized(path: Path, size: tuple[int, int]) -> np.ndarray:
    """Decode ``path`` as RGB uint8 and resize to ``size`` = (W, H) with area interpolation."""
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise UsageError(f"cannot read image {path}")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if (rgb.shape[1], rgb.shape[0]) != tuple(size):
        rgb = cv2.resize(rgb, tuple(size), interpolation=cv2.INTER_AREA)
    return rgb


def read_depth_of(ex: GroundingExample) -> tuple[np.ndarray, np.ndarray] | None:
    """(depth H×W m, K 3×3) of a datagen (BOP layout) example, or None when the folder holds no
    depth image for it (``<scene>/depth/<id>.png`` with ``scene_camera.json``'s ``depth_scale``)."""
    from cell.core.datagen.bop import read_depth

    p = Path(ex.path)
    scene = p.parent.parent
    f = scene / "depth" / f"{p.stem}.png"
    cam_file = scene / "scene_camera.json"
    if not f.exists() or not cam_file.exists():
        return None
    cams = _scene_cameras(str(cam_file))
    cam = cams.get(str(int(p.stem)))
    if cam is None:
        return None
    depth = read_depth(f, float(cam.get("depth_scale", 1.0)))
    if depth.shape != (ex.height, ex.width):
        return None
    return depth, np.asarray(cam["cam_K"], float).reshape(3, 3)


@functools.lru_cache(maxsize=64)
def _scene_cameras(path: str) -> dict[str, Any]:
    return json.loads(Path(path).read_text())


class GroundingData:
    """In-memory images (model size) and text features of a list of examples."""

    def __init__(self, examples: list[GroundingExample], image_size: tuple[int, int], encoder: Any,
                 num_token_slots: int) -> None:
        self.image_size = tuple(image_size)
        W, H = self.image_size
        self.examples: list[GroundingExample] = []
        self.images = np.zeros((0, H, W, 3), np.uint8)
        self.encoder = encoder
        self.S = num_token_slots
        self.text: list[tuple[np.ndarray, np.ndarray]] = []
        self.negatives: list[tuple[str, str, dict[str, tuple[int, int]], np.ndarray, np.ndarray]] = []
        self.extend(examples)

    def extend(self, examples: list[GroundingExample]) -> int:
        """Add examples whose image ids are new; returns how many were added."""
        have = {e.image_id for e in self.examples}
        new = [e for e in examples if e.image_id not in have]
        if not new:
            return 0
        W, H = self.image_size
        imgs = np.zeros((len(new), H, W, 3), np.uint8)
        for i, ex in enumerate(new):
            imgs[i] = read_resized(ex.path, self.image_size)
            tf = self.encoder.encode([ex.caption])
            n = int(tf.mask[0].sum())
            self.text.append((tf.features[0, :n].numpy().astype(np.float16), tf.offsets[0, :n]))
            role, caption, spans = absent_variant(ex)
            tf = self.encoder.encode([caption])
            n = int(tf.mask[0].sum())
            self.negatives.append((role, caption, spans, tf.features[0, :n].numpy().astype(np.float16),
                                   tf.offsets[0, :n]))
        self.images = np.concatenate([self.images, imgs]) if len(self.images) else imgs
        self.examples += new
        return len(new)

    def __len__(self) -> int:
        return len(self.examples)

    def batch(self, idx: Sequence[int], negative: Sequence[bool] | None = None
              ) -> tuple[Any, Any, Any, list[dict[str, Any]]]:
        """(images B×H×W×3 uint8 tensor, text features B×L×D, text mask B×L, targets).
        ``negative[k]``: use the absent-referent variant of row k (:func:`absent_variant`)."""
        import torch

        neg = list(negative) if negative is not None else [False] * len(idx)
        texts = [(self.negatives[i][3], self.negatives[i][4]) if g else self.text[i] for i, g in zip(idx, neg)]
        L = min(max(t[0].shape[0] for t in texts), self.S)
        D = texts[0][0].shape[1]
        feats = np.zeros((len(idx), L, D), np.float32)
        mask = np.zeros((len(idx), L), bool)
        targets = []
        for k, (i, g) in enumerate(zip(idx, neg)):
            f, off = texts[k]
            n = min(f.shape[0], L)
            feats[k, :n] = f[:n]
            mask[k, :n] = True
            if g:
                role, _, spans, _, _ = self.negatives[i]
                targets.append(make_target(self.examples[i], off[:n], L, self.S, spans=spans, absent=role))
            else:
                targets.append(make_target(self.examples[i], off[:n], L, self.S))
        images = torch.from_numpy(self.images[list(idx)])
        return images, torch.from_numpy(feats), torch.from_numpy(mask), targets


def span_tokens(offsets: np.ndarray, span: tuple[int, int]) -> np.ndarray:
    """Boolean mask of the (non-special) tokens overlapping ``span``."""
    from cell.core.text.encoder import span_token_mask
    return span_token_mask(offsets, span)


def absent_variant(ex: GroundingExample) -> tuple[str, str, dict[str, tuple[int, int]]]:
    """A negative caption: the target or base phrase replaced by "the <colour> <noun>" with a
    colour no visible block has (deterministic per image). Returns (replaced role, caption,
    spans of both phrases in the new caption)."""
    from cell.core.blocks.vocabulary import COLOR_SYNONYMS, TYPE_NOUNS

    rng = np.random.default_rng([ex.image_id, 7])
    role = ("target", "base")[int(rng.integers(2))]
    absent = [c for c in COLOR_SYNONYMS if c not in ex.extra.get("colors", [])] or ["purple"]
    colour = COLOR_SYNONYMS[absent[int(rng.integers(len(absent)))]]
    word = colour[int(rng.integers(len(colour)))]
    nouns = [n for ns in TYPE_NOUNS.values() for n in ns]
    s, e = ex.spans[role]
    art = "The" if ex.caption[s:s + 3] == "The" else "the"
    phrase = f"{art} {word} {nouns[int(rng.integers(len(nouns)))]}"
    caption = ex.caption[:s] + phrase + ex.caption[e:]
    shift = len(phrase) - (e - s)
    spans = {role: (s, s + len(phrase))}
    other = "base" if role == "target" else "target"
    os_, oe = ex.spans[other]
    spans[other] = (os_ + shift, oe + shift) if os_ >= e else (os_, oe)
    return role, caption, spans


def make_target(ex: GroundingExample, offsets: np.ndarray, L: int, S: int,
                spans: dict[str, tuple[int, int]] | None = None, absent: str | None = None) -> dict[str, Any]:
    """Training target of one example: referred boxes (normalised cxcywh), positive maps over
    S+1 slots, all visible boxes, and token role tags padded to L (−100 = padding). ``absent``:
    the role whose phrase names no block in view (its tokens keep their role tag, but no box)."""
    spans = spans or ex.spans
    import torch

    W, H = ex.width, ex.height
    scale = np.array([W, H, W, H], np.float32)

    def cxcywh(b: np.ndarray) -> np.ndarray:
        b = b / scale
        return np.stack([(b[..., 0] + b[..., 2]) / 2, (b[..., 1] + b[..., 3]) / 2,
                         b[..., 2] - b[..., 0], b[..., 3] - b[..., 1]], -1)

    boxes, pmaps = [], []
    roles = np.full(L, -100, np.int64)
    roles[: len(offsets)] = 0
    for role in ("target", "base"):
        m = span_tokens(offsets, spans[role])
        roles[: len(m)][m] = ROLE_TAGS[role]
        if role == absent:
            continue
        pm = np.zeros(S + 1, np.float32)
        if m.any():
            pm[: len(m)][m] = 1.0 / m.sum()
        else:
            pm[S] = 1.0
        boxes.append(cxcywh(ex.boxes[role]))
        pmaps.append(pm)
    return {"boxes": torch.from_numpy(np.stack(boxes).astype(np.float32).reshape(-1, 4)),
            "positive_map": torch.from_numpy(np.stack(pmaps).reshape(-1, S + 1)),
            "all_boxes": torch.from_numpy(cxcywh(ex.all_boxes).astype(np.float32)),
            "roles": torch.from_numpy(roles)}

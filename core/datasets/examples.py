"""Examples of a ``cell datagen`` folder for grounding: image file, instruction, the target's
and base's visible boxes (xyxy px) and phrase spans, read from ``DIR/grounding_<split>.json``
(COCO + MDETR refexp extensions, :mod:`cell.core.datagen.coco`) or, while a split is still
being generated, from the per-shard ``scene_grounding.json`` files; plus the readers of an
example's image and depth and its absent-referent variant. Shared by every grounding
evaluation and trainer."""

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

from cell.core.datagen.coco import phrase_spans
from cell.core.errors import UsageError

log = structlog.get_logger(__name__)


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
        for role, s in zip(("target", "base"), phrase_spans(im)):
            if role not in spans and s:
                spans[role] = s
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

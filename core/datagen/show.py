"""``cell datagen show``: one image with its annotations drawn, as in the paper's Fig. 3 —
target and base boxes with their phrases, every block's visible contour, pose axes of target
and base and the assembly pose (x red, y green, z blue, 3 cm), and the caption."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.datagen import bop
from cell.core.datagen.errors import DatagenError

AXIS_M = 0.03


def _draw_axes(img: np.ndarray, K: np.ndarray, T: np.ndarray, length: float = AXIS_M, thick: int = 2) -> None:
    pts = np.array([[0, 0, 0], [length, 0, 0], [0, length, 0], [0, 0, length]], float)
    P = pts @ T[:3, :3].T + T[:3, 3]
    if np.any(P[:, 2] <= 1e-3):
        return
    uv = (P @ K.T)[:, :2] / P[:, 2:3]
    o = tuple(int(round(v)) for v in uv[0])
    for i, col in zip((1, 2, 3), ((255, 0, 0), (0, 200, 0), (0, 90, 255))):
        cv2.line(img, o, tuple(int(round(v)) for v in uv[i]), col, thick, cv2.LINE_AA)


def _text(img: np.ndarray, s: str, org: tuple[int, int], col: tuple[int, int, int], scale: float = 0.45) -> None:
    (w, h), base = cv2.getTextSize(s, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x, y = org
    cv2.rectangle(img, (x - 1, y - h - 2), (x + w + 1, y + base), (0, 0, 0), -1)
    cv2.putText(img, s, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, col, 1, cv2.LINE_AA)


def render_annotations(root: str | Path, index: int, split: str | None = None) -> np.ndarray:
    """RGB image (H × (W) + caption band) of image ``index`` (its COCO id) of ``split`` (the
    first split of the dataset when None) with the annotations drawn."""
    root = Path(root)
    if not (root / bop.DATASET_FILE).exists():
        raise DatagenError(f"{root} is not a cell datagen dataset (no {bop.DATASET_FILE})")
    meta = bop.read_json(root / bop.DATASET_FILE)
    split = split or next(iter(meta["splits"]))
    gpath = root / f"grounding_{split}.json"
    if not gpath.exists():
        raise DatagenError(f"{gpath} not found: split {split!r} has not been merged yet (it is written when "
                           f"`cell datagen` finishes; rerun it to resume)")
    g = bop.read_json(gpath)
    im = next((r for r in g["images"] if r["id"] == index), None)
    if im is None:
        raise DatagenError(f"no image with index {index} in split {split!r} ({len(g['images'])} images)")
    img = bop.read_rgb(root / im["file_name"]).copy()
    K = np.asarray(im["K"])
    sd = root / split / bop.scene_name(im["scene_id"])
    gts = bop.read_json(sd / "scene_gt.json")[str(im["im_id"])]
    for gi in range(len(gts)):
        m = bop.read_mask(sd / "mask_visib" / bop.mask_name(im["im_id"], gi)).astype(np.uint8)
        cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(img, cs, -1, (255, 255, 255), 1, cv2.LINE_AA)
    colours = {"target": (255, 60, 60), "base": (60, 140, 255), "other": (200, 200, 200)}
    for a in g["annotations"]:
        if a["image_id"] != index:
            continue
        x, y, w, h = a["bbox"]
        col = colours[a["role"]]
        cv2.rectangle(img, (x, y), (x + w - 1, y + h - 1), col, 2 if a["role"] != "other" else 1)
        label = f"{a['role']}: {a['phrase']}" if a["role"] != "other" else f"{a['color']} {BLOCK_TYPES[a['category_id'] - 1]}"
        _text(img, label, (x, max(12, y - 4)), col, 0.45 if a["role"] != "other" else 0.35)
    _draw_axes(img, K, np.asarray(im["T_cam_target"]))
    _draw_axes(img, K, np.asarray(im["T_cam_base"]))
    _draw_axes(img, K, np.asarray(im["T_cam_assembly"]), thick=3)
    P = np.asarray(im["T_cam_assembly"])[:3, 3]
    uv = K @ P / P[2]
    _text(img, "assembly", (int(uv[0]) + 5, int(uv[1]) + 12), (255, 255, 0), 0.4)
    band = np.full((44, img.shape[1], 3), 25, np.uint8)
    _text(band, im["caption"][:110], (6, 17), (255, 255, 255), 0.45)
    _text(band, f"action={im['action']}  template={im['template_id']}  #{index}", (6, 36), (180, 180, 180), 0.4)
    return np.vstack([band, img])


def write_show(root: str | Path, index: int, out: str | Path, split: str | None = None) -> Path:
    """Write :func:`render_annotations` as a PNG to ``out``."""
    img = render_annotations(root, index, split)
    out = Path(out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise DatagenError(f"could not write {out}")
    return out

"""A tiny synthetic grounding set in the ``cell datagen`` file layout (coloured rectangles and
templated captions), for tests and smoke runs only — not for shipped weights."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

COLOURS = {"red": (220, 30, 30), "green": (30, 200, 40), "blue": (30, 60, 220), "yellow": (230, 220, 30)}


def write_toy_dataset(root: str | Path, n: int = 32, seed: int = 0, size: tuple[int, int] = (128, 96),
                      split: str = "train") -> Path:
    """Write ``n`` images with 2–4 coloured rectangles and captions
    "put the <c1> block on the <c2> block" into ``root``; returns ``root``."""
    root = Path(root)
    W, H = size
    rng = np.random.default_rng(seed)
    (root / split / "000000" / "rgb").mkdir(parents=True, exist_ok=True)
    images, anns = [], []
    for i in range(n):
        img = rng.integers(90, 140, size=(H, W, 3), dtype=np.uint8)
        k = int(rng.integers(2, 5))
        cols = list(rng.choice(list(COLOURS), size=k, replace=False))
        boxes = []
        for j, c in enumerate(cols):
            w, h = int(rng.integers(W // 8, W // 4)), int(rng.integers(H // 8, H // 4))
            x = int((j + 0.5) * W / k - w / 2 + rng.integers(-3, 4))
            y = int(rng.integers(2, H - h - 2))
            x = min(max(x, 0), W - w)
            img[y:y + h, x:x + w] = COLOURS[c]
            boxes.append([x, y, w, h])
        caption = f"put the {cols[0]} block on the {cols[1]} block"
        s1 = caption.index(f"the {cols[0]}")
        s2 = caption.index(f"the {cols[1]} block", s1 + 4)
        spans = [[s1, s1 + len(f"the {cols[0]} block")], [s2, s2 + len(f"the {cols[1]} block")]]
        name = f"{split}/000000/rgb/{i:06d}.png"
        cv2.imwrite(str(root / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        images.append({"id": i, "file_name": name, "width": W, "height": H, "caption": caption, "action": "stack",
                       "template_id": "verb_obj_prep_obj", "tokens_positive_eval": [[sp] for sp in spans],
                       "K": [[W, 0, W / 2], [0, W, H / 2], [0, 0, 1]]})
        for j, b in enumerate(boxes):
            role = "target" if j == 0 else "base" if j == 1 else "other"
            anns.append({"id": i * 64 + j + 1, "image_id": i, "bbox": b, "area": b[2] * b[3], "category_id": 1,
                         "iscrowd": 0, "role": role, "tokens_positive": [spans[j]] if j < 2 else []})
    (root / f"grounding_{split}.json").write_text(json.dumps({"images": images, "annotations": anns,
                                                              "categories": [{"id": 1, "name": "block"}]}))
    return root

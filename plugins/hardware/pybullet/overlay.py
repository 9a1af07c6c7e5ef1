"""Pictures of a simulated scene: block outlines, names and the instruction drawn on the image."""

from __future__ import annotations

import cv2
import numpy as np

from cell.core.blocks.vocabulary import COLORS


def _wrap(text: str, width: int) -> list[str]:
    words, lines, cur = text.split(), [], ""
    for w in words:
        if len(cur) + len(w) + 1 > width and cur:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}".strip()
    return lines + ([cur] if cur else [])


def draw_scene_overlay(rgb: np.ndarray, segmentation: np.ndarray, blocks: list[dict], body_of: dict[int, int],
                       instruction: str, target_id: int, base_id: int) -> np.ndarray:
    """Return a copy of ``rgb`` with each visible block's outline (from the segmentation),
    its id, colour and type, target (thick, labelled T) and base (labelled B), and the
    instruction at the top. ``blocks``: dicts with ``id``, ``type``, ``color``."""
    out = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR).copy()
    for b in blocks:
        mask = (segmentation == body_of[b["id"]]).astype(np.uint8)
        if not mask.any():
            continue
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        role = "T" if b["id"] == target_id else "B" if b["id"] == base_id else ""
        col = (255, 255, 255) if role else (40, 40, 40)
        cv2.drawContours(out, contours, -1, col, 3 if role else 1, cv2.LINE_AA)
        ys, xs = np.nonzero(mask)
        x, y = int(xs.mean()), int(ys.min()) - 6
        label = f"{role + ' ' if role else ''}{b['id']}: {b['color']} {b['type']}"
        r, g, bl = COLORS[b["color"]]
        cv2.putText(out, label, (max(x - 50, 2), max(y, 12)), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, label, (max(x - 50, 2), max(y, 12)), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (bl, g, r), 1, cv2.LINE_AA)
    lines = _wrap(instruction, 70)
    cv2.rectangle(out, (0, 0), (out.shape[1], 8 + 18 * len(lines)), (0, 0, 0), -1)
    for i, line in enumerate(lines):
        cv2.putText(out, line, (6, 18 + 18 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return cv2.cvtColor(out, cv2.COLOR_BGR2RGB)

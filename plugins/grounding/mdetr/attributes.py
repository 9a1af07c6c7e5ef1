"""Colour verification of grounded boxes (a deviation from MDETR, docs/mdetr.md).

The tiny MDETR trained here finds the blocks well but often gives a role's best score to the
*other* phrase's block. Where the role's phrase names a colour ("the violet piece left of the
cube"), the candidates are re-ranked: the best-scoring one whose box shows enough pixels of that
colour wins. Pixels are classified by hue and saturation (HSV), robust to the shading of the
scene: saturation below :data:`WHITE_MAX_SAT` with value above :data:`WHITE_MIN_VAL` is white,
else the nearest nominal hue of :data:`cell.core.blocks.vocabulary.COLORS`. A phrase without a
colour, or one the rule parser cannot read, is not verified.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from cell.core.blocks.vocabulary import COLORS

WHITE_MAX_SAT = 0.22
"""Saturation (0..1) below which a bright pixel is white."""
WHITE_MIN_VAL = 0.55
"""Value (0..1) above which a low-saturation pixel is white."""
MIN_SAT = 0.35
"""Saturation (0..1) a pixel needs to count for a chromatic colour."""
MIN_FRACTION = 0.12
"""Fraction of a box's central pixels that must show the colour."""


def _hue_deg(rgb: tuple[int, int, int]) -> float:
    hsv = cv2.cvtColor(np.uint8([[rgb]]), cv2.COLOR_RGB2HSV_FULL)[0, 0]
    return float(hsv[0]) * 360.0 / 256.0


_HUES = {c: _hue_deg(v) for c, v in COLORS.items() if c != "white"}


def color_fraction(rgb: np.ndarray, box_xyxy: np.ndarray, color: str, shrink: float = 0.15) -> float:
    """Fraction of the pixels in ``box_xyxy`` (px; shrunk by ``shrink`` of its size each side)
    of ``rgb`` (H×W×3 uint8) classified as ``color``."""
    H, W = rgb.shape[:2]
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    dx, dy = shrink * (x2 - x1), shrink * (y2 - y1)
    X1, Y1 = int(np.clip(np.floor(x1 + dx), 0, W - 1)), int(np.clip(np.floor(y1 + dy), 0, H - 1))
    X2, Y2 = int(np.clip(np.ceil(x2 - dx), X1 + 1, W)), int(np.clip(np.ceil(y2 - dy), Y1 + 1, H))
    patch = cv2.cvtColor(np.ascontiguousarray(rgb[Y1:Y2, X1:X2]), cv2.COLOR_RGB2HSV_FULL).reshape(-1, 3).astype(np.float32)
    h, s, v = patch[:, 0] * 360.0 / 256.0, patch[:, 1] / 255.0, patch[:, 2] / 255.0
    if color == "white":
        return float(np.mean((s < WHITE_MAX_SAT) & (v > WHITE_MIN_VAL)))
    names = list(_HUES)
    hues = np.array([_HUES[c] for c in names])
    d = np.abs(h[:, None] - hues[None])
    d = np.minimum(d, 360.0 - d)
    nearest = np.array(names)[d.argmin(1)]
    return float(np.mean((nearest == color) & (s >= MIN_SAT) & (v > 0.15)))


def phrase_color(phrase: str) -> str | None:
    """The colour the head of a referring expression names, or None."""
    from cell.core.language.parsing import parse_expression
    if not phrase:
        return None
    try:
        return parse_expression(phrase).color
    except Exception:  # noqa: BLE001 - free text the rule parser does not know
        return None


def verify_colors(decisions: dict, rgb: np.ndarray, instruction: str, iou_fn, min_fraction: float = MIN_FRACTION,
                  min_score: float = 0.02) -> dict:
    """Re-rank the role decisions (``roles.RoleDecision``; boxes normalised xyxy) of one image
    by colour: per role, the candidates whose box shows ``min_fraction`` of the phrase's colour
    and scores at least ``min_score`` are kept, in score order (the best of them first, the
    others as the alternatives the ambiguity rule weighs); the base never takes the target's box
    (``iou_fn(a, b)`` > 0.5). ``color_fit`` records the verdict: True (kept), False (no candidate
    shows the colour: the grounder refuses it as not in view), None (not verified: no colour
    named, or only boxes scoring below ``min_score`` show it; the order is unchanged)."""
    H, W = rgb.shape[:2]
    scale = np.array([W, H, W, H], float)
    out = dict(decisions)
    chosen_target = None
    for role in ("target", "base"):
        d = decisions[role]
        cands = [d.best, *d.alternatives]
        if role == "base" and chosen_target is not None:
            cands = [c for c in cands if iou_fn(c.box_xyxy, chosen_target.box_xyxy) <= 0.5] or cands
        color = phrase_color(instruction[d.span[0]:d.span[1]] if d.span else "")
        if color is not None:
            fits = [c for c in cands if color_fraction(rgb, c.box_xyxy * scale, color) >= min_fraction]
            eligible = [c for c in fits if c.score >= min_score]
            if eligible:  # blocks of another colour are no referents (nor rivals for the ambiguity rule)
                out[role] = replace(d, best=eligible[0], alternatives=tuple(eligible[1:]), color=color, color_fit=True)
            elif fits:  # the colour is there, but only on boxes the network does not believe in: no verdict
                out[role] = replace(d, best=cands[0], alternatives=tuple(cands[1:]), color=color)
            else:
                out[role] = replace(d, best=cands[0], alternatives=tuple(cands[1:]), color=color, color_fit=False)
        else:
            out[role] = replace(d, best=cands[0], alternatives=tuple(cands[1:]))
        if role == "target":
            chosen_target = out["target"].best
    return out

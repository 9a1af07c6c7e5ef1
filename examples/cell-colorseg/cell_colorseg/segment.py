"""Colour segmentation and shape classification of blocks in an RGB image."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cell.core.blocks.vocabulary import COLORS


@dataclass(frozen=True)
class Blob:
    """One segmented block: ``color`` name, guessed ``type`` (or None), box xyxy (pixels),
    centre (u, v) and area (pixels)."""

    color: str
    type: str | None
    box: tuple[float, float, float, float]
    centre: tuple[float, float]
    area: float


def _lab(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)


L_WEIGHT = 0.35
"""Weight of CIELAB lightness in the colour distance."""

_REF = {name: _lab(np.uint8([[rgb]]))[0, 0] for name, rgb in COLORS.items()}


def classify_shape(mask: np.ndarray) -> str | None:
    """Guess the block type of a binary blob from its outline."""
    cnts, hier = cv2.findContours(mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if not cnts:
        return None
    outer = max(range(len(cnts)), key=lambda i: cv2.contourArea(cnts[i]))
    c = cnts[outer]
    area = cv2.contourArea(c)
    if area < 60:
        return None
    holes = [cnts[i] for i in range(len(cnts)) if hier[0][i][3] == outer and cv2.contourArea(cnts[i]) > 0.03 * area]
    (_, _), (w, h), _ = cv2.minAreaRect(c)
    aspect = max(w, h) / max(min(w, h), 1.0)
    perim = cv2.arcLength(c, True)
    circ = 4 * np.pi * area / max(perim * perim, 1.0)
    hull = cv2.convexHull(c)
    solidity = area / max(cv2.contourArea(hull), 1.0)
    if holes:
        return "hole_block"
    if solidity < 0.85:
        return "slot_block"
    if aspect > 3.0:
        return "tongue"
    if circ > 0.8 and aspect < 1.3:
        return "peg" if area < 1400 else "cylinder"
    if aspect > 1.6:
        return "bar"
    return "cube"


def segment(rgb: np.ndarray, *, max_distance: float = 28.0, min_area: int = 120, depth: np.ndarray | None = None,
            intrinsics=None) -> list[Blob]:  # type: ignore[no-untyped-def]
    """Blobs of each block colour: pixels within ``max_distance`` (CIELAB) of the colour's
    nominal value, split into connected components of at least ``min_area`` pixels. With
    ``depth`` (m) and ``intrinsics`` the type comes from metric measurements (height above
    the support plane, top-face size), else from the 2-D outline."""
    lab = _lab(rgb)
    names = list(_REF)
    w = np.array([L_WEIGHT, 1.0, 1.0], np.float32)  # shading changes lightness far more than chroma
    d = np.stack([np.linalg.norm((lab - _REF[n]) * w, axis=2) for n in names])
    best = d.argmin(axis=0)
    near = d.min(axis=0) < max_distance
    blobs: list[Blob] = []
    kernel = np.ones((3, 3), np.uint8)
    plane = None
    if depth is not None and intrinsics is not None:
        from cell_colorseg.geometry import backproject, fit_plane
        bg = ~near & (depth > 0)
        vs, us = np.nonzero(bg[::6, ::6])
        vs, us = vs * 6, us * 6
        if len(us) > 50:
            plane = fit_plane(backproject(depth, intrinsics, us, vs), np.random.default_rng(0))
    for k, name in enumerate(names):
        m = ((best == k) & near).astype(np.uint8)
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, kernel)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))  # join faces split by edges
        n, labels, stats, cents = cv2.connectedComponentsWithStats(m)
        for i in range(1, n):
            x, y, w, h, a = stats[i]
            if a < min_area:
                continue
            blob_mask = labels[y:y + h, x:x + w] == i
            if plane is not None:
                from cell_colorseg.geometry import backproject, classify, measure
                vv, uu = np.nonzero(blob_mask & (depth[y:y + h, x:x + w] > 0))
                typ = classify(measure(backproject(depth, intrinsics, uu + x, vv + y), plane))
            else:
                typ = classify_shape(np.pad(blob_mask, 2))
            blobs.append(Blob(name, typ, (float(x), float(y), float(x + w), float(y + h)),
                              (float(cents[i][0]), float(cents[i][1])), float(a)))
    return blobs

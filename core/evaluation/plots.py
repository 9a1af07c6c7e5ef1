"""Evaluation figures: accuracy-versus-threshold curves per block type and example overlays
(contours and axes of estimated and true poses, as the paper's Fig. 3)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from cell.core.blocks.catalog import get_block
from cell.core.blocks.vocabulary import BLOCK_TYPES


def accuracy_curves(obj_rows: list[tuple[str, dict[str, Any]]], asm_rows: list[tuple[str, dict[str, Any]]], out: Path) -> None:
    """``accuracy_object.png`` / ``accuracy_assembly.png``: % of ADD(-S) < k·d over k ∈ [0, 0.2]
    per block type."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ks = np.linspace(0, 0.2, 81)
    for name, rows in (("object", obj_rows), ("assembly", asm_rows)):
        fig, ax = plt.subplots(figsize=(6, 4))
        for ty in BLOCK_TYPES:
            e = np.array([c.get("_add", np.inf) / get_block(ty).diameter for t, c in rows if t == ty])
            if e.size:
                ax.plot(ks, [100 * np.mean(e < k) for k in ks], label=ty)
        ax.axvline(0.1, color="k", lw=0.5, ls="--")
        ax.set_xlabel("ADD(-S) threshold (× diameter)")
        ax.set_ylabel("accuracy (%)")
        ax.set_ylim(0, 100)
        ax.set_title(f"{name} pose")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / f"accuracy_{name}.png", dpi=100)
        plt.close(fig)


def _draw_pose(img: np.ndarray, block_type: str, T: np.ndarray, K: np.ndarray, color: tuple[int, int, int]) -> None:
    mesh = get_block(block_type).mesh
    V = mesh.vertices @ T[:3, :3].T + T[:3, 3]
    if np.any(V[:, 2] <= 1e-3):
        return
    uv = (V @ K.T)[:, :2] / V[:, 2:3]
    mask = np.zeros(img.shape[:2], np.uint8)
    for f in mesh.faces:
        cv2.fillConvexPoly(mask, np.round(uv[f]).astype(np.int32), 1)
    cs, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(img, cs, -1, color, 1, cv2.LINE_AA)
    L = 0.6 * max(get_block(block_type).size)
    P = np.array([[0, 0, 0], [L, 0, 0], [0, L, 0], [0, 0, L]]) @ T[:3, :3].T + T[:3, 3]
    q = np.round((P @ K.T)[:, :2] / P[:, 2:3]).astype(int)
    for i, c in zip((1, 2, 3), ((255, 0, 0), (0, 255, 0), (0, 0, 255))):
        cv2.line(img, tuple(q[0]), tuple(q[i]), c, 1, cv2.LINE_AA)


def overlays(examples: list[dict[str, Any]], out: Path) -> None:
    """``overlay_<i>.png``: left — target and base, right — assembly pose; estimate in yellow,
    truth in cyan; axes x/y/z in red/green/blue."""
    for i, ex in enumerate(examples):
        left, right = ex["rgb"].copy(), ex["rgb"].copy()
        for (ty, T), (_, Tg) in zip(ex["est"][:2], ex["gt"][:2]):
            _draw_pose(left, ty, Tg, ex["K"], (0, 255, 255))
            _draw_pose(left, ty, T, ex["K"], (255, 255, 0))
        _draw_pose(right, ex["gt"][2][0], ex["gt"][2][1], ex["K"], (0, 255, 255))
        _draw_pose(right, ex["est"][2][0], ex["est"][2][1], ex["K"], (255, 255, 0))
        img = np.hstack([left, right])
        cv2.putText(img, ex["instruction"][:110], (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.imwrite(str(out / f"overlay_{i}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))

"""Per-block-type geometry the network needs: surface points (point matching, ADD), symmetry
rotations (closest-symmetric losses, ADD-S, canonical targets) and farthest-point-sampled
surface-region centres. Block frame, metres. numpy only."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from cell.core.blocks.catalog import get_block
from cell.core.blocks.vocabulary import BLOCK_TYPES

N_SYM = 72
"""Discretisation steps of a continuous symmetry (5°)."""


def surface_points(block_type: str, n: int = 500, seed: int = 0) -> np.ndarray:
    """n×3 points sampled uniformly (area-weighted) on the block's mesh surface, metres: the
    sampling the metrics use (:func:`cell.core.metrics.eval_points`)."""
    from cell.core.metrics import eval_points

    return eval_points(block_type, n, seed)


@lru_cache(maxsize=None)
def symmetry_transforms(block_type: str) -> np.ndarray:
    """K×4×4 symmetry transforms of a block type (identity first), continuous axes in 5° steps."""
    S = np.stack(get_block(block_type).symmetry_transforms(N_SYM))
    S.setflags(write=False)
    return S


@lru_cache(maxsize=None)
def padded_symmetry_rotations() -> np.ndarray:
    """T×K×3×3 symmetry rotations of every block type (T = 7, in BLOCK_TYPES order), padded to
    the largest K with repeats of the identity (harmless for min-over-symmetries)."""
    rots = [symmetry_transforms(t)[:, :3, :3] for t in BLOCK_TYPES]
    K = max(len(r) for r in rots)
    out = np.tile(np.eye(3), (len(rots), K, 1, 1))
    for i, r in enumerate(rots):
        out[i, :len(r)] = r
    return out


@lru_cache(maxsize=None)
def region_centres(block_type: str, n_regions: int) -> np.ndarray:
    """n_regions×3 farthest-point-sampled surface points (the region centres), metres."""
    pts = surface_points(block_type, 2000, 1)
    chosen = [int(np.argmin(np.linalg.norm(pts, axis=1)))]
    d = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(n_regions - 1):
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(pts - pts[k], axis=1))
    return pts[chosen].copy()


def region_labels(xyz: np.ndarray, block_type: str, n_regions: int) -> np.ndarray:
    """Region label (1..n) of each N×3 object point (0 is reserved for background)."""
    c = region_centres(block_type, n_regions)
    d = ((xyz[:, None, :] - c[None]) ** 2).sum(-1)
    return (np.argmin(d, axis=1) + 1).astype(np.uint8)


def is_symmetric(block_type: str) -> bool:
    """True when the block has any symmetry (ADD-S is used for it)."""
    return len(symmetry_transforms(block_type)) > 1


def type_index(block_type: str) -> int:
    """0-based index in BLOCK_TYPES."""
    return BLOCK_TYPES.index(block_type)

"""Whether a block left standing at a pose stays there: the static tipping test.

A block resting on its bottom face (the −z face of its frame) tips over when the vertical line
through its centre of mass leaves its footprint. On a sloped support plane a tall, thin block
(the tongue: 10 mm thick, 50 mm tall, tipping at 11.3° across its thin side; with the margin
below, at 6.8°) can stand where it
was dropped yet not where an assembly leaves it, turned about the vertical. Frames: world z up
(gravity along −z), poses 4×4 in metres.
"""

from __future__ import annotations

import numpy as np

from cell.core.blocks.catalog import BlockSpec

FOOTPRINT_MARGIN: float = 0.6
"""Fraction of the footprint's half size the gravity line must stay within. Opening the fingers
disturbs the block: a tongue left on a drum on a 10° slope with its gravity line at 67 % of its
half thickness fell when the pads let go, even set down rather than dropped."""


def tips_over(spec: BlockSpec, T_world_block: np.ndarray, up: np.ndarray | None = None, *,
              margin: float = FOOTPRINT_MARGIN) -> bool:
    """True when ``spec`` standing on its bottom face at ``T_world_block`` (4×4, m) would tip
    under gravity along ``−up`` (default world −z): the gravity line through the centre of mass
    meets the bottom face's plane outside ``margin`` × its footprint (the bounding rectangle of
    the block, its circle for a round block), or the bottom face does not face down at all."""
    u = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    g = np.asarray(T_world_block, dtype=np.float64)[:3, :3].T @ (-u / np.linalg.norm(u))
    if g[2] >= -1e-6:
        return True
    h = spec.half_extents
    com = np.asarray(spec.mass_properties.com, dtype=np.float64)
    drop = com[2] + h[2]                                  # CoM height above the bottom face
    hit = com[:2] + drop * g[:2] / -g[2]                  # where the gravity line meets the bottom face
    if spec.symmetries.continuous:
        return bool(np.linalg.norm(hit) > margin * h[0])
    return bool(abs(hit[0]) > margin * h[0] or abs(hit[1]) > margin * h[1])

"""Procedural textures for the support plane (written once per process into a cache folder)."""

from __future__ import annotations

import tempfile
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

N_TEXTURES = 8


def _texture(i: int, size: int = 128) -> np.ndarray:
    rng = np.random.default_rng(1000 + i)
    base = rng.uniform(60, 200, size=3)
    kind = i % 4
    yy, xx = np.mgrid[0:size, 0:size]
    if kind == 0:   # wood-like stripes
        f = rng.uniform(4, 12)
        v = 0.5 + 0.5 * np.sin(2 * np.pi * f * yy / size + 3 * np.sin(2 * np.pi * xx / size))
    elif kind == 1:  # checker
        c = int(rng.integers(8, 32))
        v = ((xx // c + yy // c) % 2).astype(float)
    elif kind == 2:  # blotchy noise
        n = rng.uniform(0, 1, size=(8, 8))
        v = cv2.resize(n, (size, size), interpolation=cv2.INTER_CUBIC)
    else:           # fine grain
        v = rng.uniform(0, 1, size=(size, size))
    v = (v - v.min()) / (np.ptp(v) + 1e-9)
    amp = rng.uniform(15, 45)
    img = np.clip(base[None, None, :] + amp * (v[..., None] - 0.5), 0, 255).astype(np.uint8)
    return img


@lru_cache(maxsize=1)
def texture_paths() -> tuple[Path, ...]:
    """Paths of :data:`N_TEXTURES` PNG textures (deterministic content)."""
    d = Path(tempfile.gettempdir()) / "cell-textures-v1"
    d.mkdir(parents=True, exist_ok=True)
    out = []
    for i in range(N_TEXTURES):
        path = d / f"plane_{i}.png"
        if not path.exists():
            tmp = path.with_suffix(".tmp.png")
            cv2.imwrite(str(tmp), cv2.cvtColor(_texture(i), cv2.COLOR_RGB2BGR))
            tmp.replace(path)
        out.append(path)
    return tuple(out)

"""Feature statistics as LeRobot keeps them: ``min``, ``max``, ``mean``, ``std``, ``count`` and
the quantiles ``q01``, ``q10``, ``q50``, ``q90``, ``q99``, per episode (in the episode's row of
``meta/episodes``, columns ``stats/<feature>/<stat>``) and over the dataset (``meta/stats.json``).

Vectors get one value per entry (state and action: rad, the gripper entry m; timestamps s);
images one per colour channel, of pixel values scaled to [0, 1], shaped (3, 1, 1).
"""

from __future__ import annotations

from typing import Any

import numpy as np

QUANTILES: tuple[float, ...] = (0.01, 0.10, 0.50, 0.90, 0.99)
STAT_NAMES: tuple[str, ...] = ("min", "max", "mean", "std", "count", *(f"q{int(round(q * 100)):02d}" for q in QUANTILES))

Stats = dict[str, np.ndarray]
"""One feature's statistics, by name."""


def vector_stats(values: np.ndarray) -> Stats:
    """Statistics of ``values`` ((N,) or (N, D), N ≥ 1) over the frames: shape (D,) ((1,) for
    scalars); ``count`` (1,) = N."""
    v = np.asarray(values, np.float64)
    v = v.reshape(v.shape[0], -1)
    out: Stats = {"min": v.min(0), "max": v.max(0), "mean": v.mean(0), "std": v.std(0),
                  "count": np.array([v.shape[0]], np.int64)}
    for q, name in zip(QUANTILES, STAT_NAMES[5:]):
        out[name] = np.quantile(v, q, axis=0)
    return out


def image_stats(images: np.ndarray) -> Stats:
    """Per-channel statistics of ``images`` ((N, H, W, C) uint8) scaled to [0, 1], each of
    shape (C, 1, 1); ``count`` (1,) = N. All come from the channels' 256-bin histograms: exact,
    and cheap on millions of pixels (a quantile is the smallest value whose cumulative share
    reaches it, the inverted-CDF definition)."""
    imgs = np.asarray(images)
    if imgs.ndim != 4 or imgs.dtype != np.uint8 or imgs.shape[0] < 1:
        raise ValueError(f"images must be (N ≥ 1, H, W, C) uint8, got {imgs.shape} {imgs.dtype}")
    channels = imgs.shape[-1]
    codes = imgs.reshape(-1, channels).astype(np.int32) + 256 * np.arange(channels, dtype=np.int32)
    hist = np.bincount(codes.ravel(), minlength=256 * channels).reshape(channels, 256).astype(np.float64)
    values = np.arange(256, dtype=np.float64)
    total = hist.sum(1)
    mean = (hist * values).sum(1) / total
    std = np.sqrt(np.maximum((hist * values ** 2).sum(1) / total - mean ** 2, 0.0))
    seen = hist > 0
    lo = np.array([values[row].min() for row in seen])
    hi = np.array([values[row].max() for row in seen])
    cdf = np.cumsum(hist, axis=1)
    out: Stats = {}
    for name, v in (("min", lo), ("max", hi), ("mean", mean), ("std", std)):
        out[name] = (v / 255.0).reshape(-1, 1, 1)
    out["count"] = np.array([imgs.shape[0]], np.int64)
    for q, name in zip(QUANTILES, STAT_NAMES[5:]):
        v = np.array([np.searchsorted(cdf[c], q * total[c], side="left") for c in range(channels)], np.float64)
        out[name] = (v / 255.0).reshape(-1, 1, 1)
    return out


def aggregate(per_episode: list[Stats]) -> Stats:
    """The statistics over several episodes' frames from their own: ``min`` / ``max`` exact,
    ``mean`` and ``std`` exact (weighted by ``count``), and quantiles, which cannot be
    recovered from the episodes' own, as LeRobot bounds them: the lowest of the episodes' for
    q01 … q50, the highest for q90 and q99."""
    if not per_episode:
        raise ValueError("no statistics to aggregate")
    counts = np.array([float(s["count"][0]) for s in per_episode])
    means = np.stack([np.asarray(s["mean"], float) for s in per_episode])
    var = np.stack([np.asarray(s["std"], float) ** 2 for s in per_episode])
    w = (counts / counts.sum()).reshape((-1,) + (1,) * (means.ndim - 1))
    mean = (means * w).sum(0)
    out: Stats = {"min": np.min(np.stack([s["min"] for s in per_episode]), 0),
                  "max": np.max(np.stack([s["max"] for s in per_episode]), 0),
                  "mean": mean, "std": np.sqrt(((var + (means - mean) ** 2) * w).sum(0)),
                  "count": np.array([int(counts.sum())], np.int64)}
    for name in STAT_NAMES[5:]:
        qs = np.stack([np.asarray(s[name], float) for s in per_episode])
        out[name] = qs.min(0) if int(name[1:]) <= 50 else qs.max(0)
    return out


def to_json(stats: dict[str, Stats]) -> dict[str, dict[str, Any]]:
    """``stats.json``'s document: every array as (nested) lists."""
    return {key: {name: np.asarray(v).tolist() for name, v in s.items()} for key, s in stats.items()}

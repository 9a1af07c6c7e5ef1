"""Helpers the suites share: IoU, ADD(-S), input fingerprints, timing."""

from __future__ import annotations

import hashlib
import statistics
import time
from typing import Any, Callable

import numpy as np

from cell.core.data import Observation
from cell.core.data.grounding import box_iou as iou  # noqa: F401 - re-exported for the suites


def add_s(T_est: np.ndarray, T_true: np.ndarray, points: np.ndarray, symmetries: list[np.ndarray]) -> float:
    """ADD over the block's symmetries (m): min over S of the mean distance between the model
    points under ``T_est`` and under ``T_true · S`` (the BOP-style symmetric ADD)."""
    P = np.c_[points, np.ones(len(points))]
    pe = (T_est @ P.T).T[:, :3]
    best = np.inf
    for S in symmetries:
        pt = (T_true @ S @ P.T).T[:, :3]
        best = min(best, float(np.linalg.norm(pe - pt, axis=1).mean()))
    return best


def fingerprint(obs: Observation) -> str:
    """A digest of an observation's arrays (to check a stage did not mutate its inputs)."""
    h = hashlib.sha1(obs.rgb.tobytes())
    if obs.depth is not None:
        h.update(obs.depth.tobytes())
    h.update(obs.camera.T_world_cam.tobytes())
    return h.hexdigest()


def median_seconds(fn: Callable[[], Any], repeat: int = 3) -> float:
    """Median wall time (s) of ``fn`` over ``repeat`` calls."""
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)

"""Helpers the suites share: IoU, input fingerprints, timing, the robot model (the metrics:
:mod:`cell.core.metrics`)."""

from __future__ import annotations

import hashlib
import statistics
import time
from functools import lru_cache
from typing import Any, Callable


from cell.core.data import Observation
from cell.core.data.grounding import box_iou as iou  # noqa: F401 - re-exported for the suites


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


@lru_cache(maxsize=1)
def robot_model() -> tuple[Any, Any]:
    """The project robot's Pinocchio arm model (fingers locked; world = robot base, m) and its
    data, built once per process."""
    from cell.core.robot.kinematics import load_pinocchio_model

    model = load_pinocchio_model()
    return model, model.createData()

"""A task never asks for a block to stand where it tips over (static test, real PyBullet scene)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import structlog
from structlog.testing import capture_logs

from cell.core.assembly.stability import tips_over
from cell.core.blocks.catalog import get_block
from cell.core.geometry import make_transform


def tilted(axis: str, deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) if axis == "x" else np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return make_transform(R, [0.0, 0.0, 0.0])


def test_a_tongue_tips_across_its_thin_side_only() -> None:
    tongue = get_block("tongue")                   # 10 × 40 × 50 mm: tips at atan(5/25) = 11.3° across x
    assert not tips_over(tongue, np.eye(4))
    assert not tips_over(tongue, tilted("y", 6.0))
    assert tips_over(tongue, tilted("y", 8.0))       # beyond 60 % of the footprint
    assert not tips_over(tongue, tilted("x", 15.0))  # across its 40 mm side it stands
    assert tips_over(tongue, tilted("x", 180.0))     # upside down: not resting on its bottom face
    for t in ("cube", "bar", "cylinder", "hole_block", "slot_block"):
        assert not tips_over(get_block(t), tilted("y", 15.0)), t   # the steepest table the scenes draw
    peg = get_block("peg")                           # 20 mm across, 50 mm tall: tips at 21.8°, margin 13.5°
    assert not tips_over(peg, tilted("x", 12.0)) and tips_over(peg, tilted("x", 15.0))


@pytest.mark.parametrize("seed", [30069])
def test_the_task_sampler_rejects_a_tongue_that_would_fall(seed: int) -> None:
    from cell.plugins.hardware.pybullet.driver import PyBulletDriver
    from cell.plugins.hardware.pybullet.oracle import PyBulletOracle

    drv = PyBulletDriver()
    drv.setup()
    try:
        oracle = PyBulletOracle(drv, target_type="tongue")
        # the sampler says why at debug level: let debug through whatever level an earlier test configured
        # (the conftest fixture restores the configuration afterwards)
        structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.DEBUG))
        with capture_logs() as logs:
            oracle.reset(seed)
        assert any(e["event"].startswith("task rejected: the target would tip") for e in logs)
        w = oracle.world
        assert not tips_over(get_block(w.scene.spec.block(oracle.task.target_id).type), w.T_world_assembly_now())
    finally:
        drv.close()

"""TOPP-RA timing: limits respected at the controller period and at 1 ms, rest to rest."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.errors import TrajectoryInfeasible
from cell.core.robot.description import HOME_Q
from cell.core.robot.limits import iiwa14_limits
from cell.core.safety.guard import SafetyGuard
from cell.plugins.motion.pinocchio.timing import TimingOptions, densify, time_parameterize


def test_densify_bounds_steps() -> None:
    W = densify(np.array([np.zeros(7), np.full(7, 0.5)]), 0.05)
    assert np.max(np.abs(np.diff(W, axis=0))) <= 0.05 + 1e-12
    assert np.allclose(W[-1], 0.5)


@pytest.mark.parametrize("scale", [0.5, 0.2])
def test_trajectory_within_scaled_limits(scale: float) -> None:
    L = iiwa14_limits()
    rng = np.random.default_rng(3)
    W = np.array([HOME_Q, HOME_Q + rng.uniform(-0.4, 0.4, 7), HOME_Q + rng.uniform(-0.4, 0.4, 7)])
    tr = time_parameterize(W, L, TimingOptions(velocity_scale=scale, acceleration_scale=scale))
    assert tr.t[0] == 0 and np.all(np.diff(tr.t) > 0)
    assert np.allclose(tr.q[0], W[0]) and np.allclose(tr.q[-1], W[-1])
    assert np.allclose(tr.qd[0], 0) and np.allclose(tr.qd[-1], 0)
    SafetyGuard(L, velocity_scale=scale, acceleration_scale=scale).check_trajectory(tr, dt=0.005)
    # 1 ms resampling of the 5 ms samples (cubic Hermite) stays within the full limits
    SafetyGuard(L).check_trajectory(tr, dt=0.001)
    v = np.diff(tr.q, axis=0) / np.diff(tr.t)[:, None]
    assert np.max(np.abs(v) / L.velocity) <= scale * 1.02


def test_zero_motion_is_a_short_hold() -> None:
    tr = time_parameterize(np.array([HOME_Q, HOME_Q]), iiwa14_limits())
    assert tr.q.shape[0] == 2 and np.allclose(tr.q, HOME_Q)


def test_impossible_path_is_a_typed_error() -> None:
    L = iiwa14_limits()
    W = np.array([HOME_Q, np.array(HOME_Q) + np.array([0, 0, 0, -1.5, 0, 0, 0])])  # beyond the A4 limit
    with pytest.raises(TrajectoryInfeasible):
        time_parameterize(W, L)

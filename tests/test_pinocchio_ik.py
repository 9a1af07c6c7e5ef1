"""IK of the pinocchio plugin: accuracy, limits, typed failure (real Pinocchio + pink)."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.errors import IKInfeasible
from cell.core.geometry import make_transform
from cell.core.robot.description import HOME_Q
from cell.plugins.motion.pinocchio.ik import IKSolver, pose_error
from cell.plugins.motion.pinocchio.model import load_robot_model


@pytest.fixture(scope="module")
def solver() -> IKSolver:
    return IKSolver(load_robot_model())


def test_model_uses_project_limits(solver: IKSolver) -> None:
    from cell.core.robot.limits import POSITION_UPPER, VELOCITY
    m = solver.robot.model
    assert np.allclose(m.upperPositionLimit, POSITION_UPPER)
    assert np.allclose(m.velocityLimit, VELOCITY)
    T = solver.robot.fk(HOME_Q)
    assert np.allclose(T[:3, 3], [0.60, 0.0, 0.45], atol=2e-3)
    assert T[2, 2] < -0.99  # tool z points down at home


def test_random_reachable_poses_within_tolerance(solver: IKSolver) -> None:
    rng = np.random.default_rng(7)
    rm = solver.robot
    solved = 0
    for _ in range(40):
        q = np.clip(HOME_Q + rng.normal(0, 0.4, 7), rm.limits.lower + 0.1, rm.limits.upper - 0.1)
        T = rm.fk(q)
        sol = solver.try_solve(T)
        if sol is None:
            continue
        solved += 1
        dp, dr = pose_error(rm.fk(sol), T)
        assert dp <= 1e-3 and dr <= np.deg2rad(0.5)
        assert rm.within_limits(sol, 0.04 - 1e-9)
    assert solved >= 38


def test_posture_keeps_elbow_up(solver: IKSolver) -> None:
    T = make_transform(np.diag([-1.0, 1.0, -1.0]), [0.55, 0.1, 0.15])
    q = solver.solve(T)
    assert q[3] < 0 and q[1] > 0  # same elbow branch as HOME_Q


def test_unreachable_pose_raises_naming_it(solver: IKSolver) -> None:
    T = make_transform(np.diag([-1.0, 1.0, -1.0]), [2.0, 0.0, 0.1])
    with pytest.raises(IKInfeasible) as ei:
        solver.solve(T, name="grasp")
    assert "grasp" in str(ei.value) and "2.0" in str(ei.value)
    assert np.allclose(ei.value.T_world_tcp, T)

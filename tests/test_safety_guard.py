"""The shared safety guard: trajectory and per-cycle command checks."""

from __future__ import annotations

import time

import numpy as np
import pytest

from cell.core.data import JointTrajectory
from cell.core.errors import SafetyViolation
from cell.core.robot.description import HOME_Q
from cell.core.robot.limits import JOINT_NAMES, iiwa14_limits
from cell.core.safety import SafetyGuard

DT = 0.005


def quintic(q0: np.ndarray, q1: np.ndarray, T: float, dt: float = DT) -> JointTrajectory:
    """Rest-to-rest quintic from q0 to q1 in T seconds, sampled every dt."""
    t = np.arange(0.0, T + 1e-12, dt)
    if t[-1] < T - 1e-12:
        t = np.r_[t, T]
    s = t / T
    d = (q1 - q0)[None, :]
    pos = (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]
    vel = ((30 * s**2 - 60 * s**3 + 30 * s**4) / T)[:, None]
    acc = ((60 * s - 180 * s**2 + 120 * s**3) / T**2)[:, None]
    return JointTrajectory(t=t, q=q0 + pos * d, qd=vel * d, qdd=acc * d, joint_names=JOINT_NAMES)


@pytest.fixture
def guard() -> SafetyGuard:
    return SafetyGuard(iiwa14_limits())


def test_accepts_a_valid_trajectory(guard: SafetyGuard) -> None:
    q1 = HOME_Q + np.array([0.4, -0.3, 0.5, 0.4, -0.6, 0.3, 1.0])
    traj = quintic(HOME_Q, q1, 3.0)
    stream = guard.check_trajectory(traj, DT, q_start=HOME_Q)
    assert stream.shape == (601, 7)
    np.testing.assert_allclose(stream[0], HOME_Q)
    np.testing.assert_allclose(stream[-1], q1)


def test_rejects_position_past_limit_naming_the_joint(guard: SafetyGuard) -> None:
    lim = iiwa14_limits()
    q1 = HOME_Q.copy()
    q1[3] = lim.lower[3] + 0.01   # inside the hard limit but inside the 0.035 rad margin
    with pytest.raises(SafetyViolation) as e:
        guard.check_trajectory(quintic(HOME_Q, q1, 4.0), DT)
    assert e.value.joint == "iiwa_joint_4" and e.value.quantity == "position"
    assert e.value.limit == pytest.approx(lim.lower[3] + 0.035)
    assert "iiwa_joint_4" in str(e.value)


def test_rejects_a_too_fast_trajectory(guard: SafetyGuard) -> None:
    q1 = HOME_Q.copy()
    q1[5] -= 1.5  # 1.5 rad in 0.8 s: quintic peak speed 2.81 rad/s > 2.356 rad/s
    with pytest.raises(SafetyViolation) as e:
        guard.check_trajectory(quintic(HOME_Q, q1, 0.8), DT)
    assert e.value.joint == "iiwa_joint_6" and e.value.quantity in ("velocity", "acceleration")
    slow = SafetyGuard(iiwa14_limits(), velocity_scale=0.2)
    with pytest.raises(SafetyViolation) as e:
        slow.check_trajectory(quintic(HOME_Q, q1, 3.0), DT)
    assert e.value.joint == "iiwa_joint_6" and e.value.quantity == "velocity"
    assert abs(e.value.value) > e.value.limit


def test_rejects_an_abrupt_start(guard: SafetyGuard) -> None:
    t = np.arange(0, 1.0 + 1e-9, DT)
    qd = np.zeros((t.size, 7))
    qd[:, 0] = 0.5
    q = HOME_Q + t[:, None] * qd
    traj = JointTrajectory(t=t, q=q, qd=qd, qdd=np.zeros_like(q), joint_names=JOINT_NAMES)
    with pytest.raises(SafetyViolation) as e:
        guard.check_trajectory(traj, DT)
    assert e.value.joint == "iiwa_joint_1" and e.value.quantity == "acceleration"
    guard.check_trajectory(traj, DT, from_rest=False, to_rest=False)  # a moving continuation is fine


def test_rejects_nan_naming_the_joint(guard: SafetyGuard) -> None:
    traj = quintic(HOME_Q, HOME_Q + 0.2, 2.0)
    q = np.array(traj.q)
    q[50, 2] = np.nan
    object.__setattr__(traj, "q", q)  # a malformed trajectory that bypassed validation
    with pytest.raises(SafetyViolation) as e:
        guard.check_trajectory(traj, DT)
    assert e.value.joint == "iiwa_joint_3" and e.value.quantity == "nan"


def test_rejects_wrong_joint_names_and_far_start(guard: SafetyGuard) -> None:
    traj = quintic(HOME_Q, HOME_Q + 0.1, 1.0)
    renamed = JointTrajectory(t=traj.t, q=traj.q, qd=traj.qd, qdd=traj.qdd,
                              joint_names=tuple(f"j{i}" for i in range(7)))
    with pytest.raises(SafetyViolation) as e:
        guard.check_trajectory(renamed, DT)
    assert e.value.quantity == "joint_names"
    measured = HOME_Q.copy()
    measured[4] += 0.05
    with pytest.raises(SafetyViolation) as e:
        guard.check_trajectory(traj, DT, q_start=measured)
    assert e.value.joint == "iiwa_joint_5" and e.value.quantity == "start"


def test_coarse_trajectory_is_resampled_smoothly(guard: SafetyGuard) -> None:
    fine = quintic(HOME_Q, HOME_Q + 0.4, 3.0, dt=0.001)
    coarse = JointTrajectory(t=fine.t[::40], q=fine.q[::40], qd=fine.qd[::40], qdd=fine.qdd[::40],
                             joint_names=JOINT_NAMES)
    stream = guard.check_trajectory(coarse, DT)
    ref = fine.q[::5]
    assert np.abs(stream - ref).max() < 1e-4


def test_check_command(guard: SafetyGuard) -> None:
    q = HOME_Q.copy()
    guard.check_command(q + 0.001, q, DT)
    with pytest.raises(SafetyViolation) as e:
        step = np.zeros(7)
        step[6] = 0.02   # 4 rad/s at 5 ms
        guard.check_command(q + step, q, DT)
    assert e.value.joint == "iiwa_joint_7" and e.value.quantity == "velocity"
    bad = q.copy()
    bad[1] = np.nan
    with pytest.raises(SafetyViolation) as e:
        guard.check_command(bad, q, DT)
    assert e.value.joint == "iiwa_joint_2" and e.value.quantity == "nan"
    lim = iiwa14_limits()
    edge = q.copy()
    edge[0] = lim.upper[0] - 0.01
    with pytest.raises(SafetyViolation) as e:
        guard.check_command(edge, edge, DT)
    assert e.value.joint == "iiwa_joint_1" and e.value.quantity == "position"


def test_a_zero_or_non_finite_period_is_a_safety_violation(guard: SafetyGuard) -> None:
    traj = quintic(HOME_Q, HOME_Q + 0.1, 1.0)
    for dt in (0.0, -0.005, float("nan"), float("inf")):
        with pytest.raises(SafetyViolation) as e:
            guard.check_trajectory(traj, dt)
        assert e.value.quantity == "period"
        with pytest.raises(SafetyViolation):
            guard.check_command(HOME_Q, HOME_Q, dt)


def test_check_command_judges_the_step_by_the_time_that_really_elapsed(guard: SafetyGuard) -> None:
    step = np.zeros(7)
    step[0] = 0.8 * guard.v_max[0] * DT            # fine when the commands are 5 ms apart
    guard.check_command(HOME_Q + step, HOME_Q, DT)
    with pytest.raises(SafetyViolation) as e:      # too fast when they come every 0.5 ms
        guard.check_command(HOME_Q + step, HOME_Q, DT / 10)
    assert e.value.joint == "iiwa_joint_1" and e.value.quantity == "velocity"


def test_a_non_finite_trajectory_sample_names_its_joint() -> None:
    from cell.core.errors import ValidationError
    q = np.tile(HOME_Q, (3, 1))
    q[1, 4] = np.inf
    with pytest.raises(ValidationError, match="iiwa_joint_5 at sample 1"):
        JointTrajectory(t=[0.0, 0.1, 0.2], q=q, qd=np.zeros((3, 7)), qdd=np.zeros((3, 7)), joint_names=JOINT_NAMES)


def test_check_is_fast(guard: SafetyGuard) -> None:
    traj = quintic(HOME_Q, HOME_Q + np.array([1.0, 0.5, -1.0, 0.8, 1.2, -0.8, 2.0]), 10.0)
    guard.check_trajectory(traj, DT)
    t0 = time.perf_counter()
    for _ in range(10):
        guard.check_trajectory(traj, DT)
    per_call = (time.perf_counter() - t0) / 10
    assert per_call < 0.02, per_call   # ~1 ms measured; generous for loaded CI machines

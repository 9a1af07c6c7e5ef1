"""Time-parameterised joint trajectories and the motion plans built from them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cell.core.data._check import finite_float, frozen_array
from cell.core.data.robot import _names
from cell.core.errors import ValidationError


@dataclass(frozen=True)
class JointTrajectory:
    """Samples of a joint trajectory.

    ``t``: N strictly increasing times (s), starting at 0. ``q``, ``qd``, ``qdd``: N×n joint
    positions (rad), velocities (rad/s) and accelerations (rad/s²). ``joint_names``: n names.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    joint_names: tuple[str, ...]

    def __post_init__(self) -> None:
        t = frozen_array(self.t, "t", shape=(None,))
        if t.shape[0] < 1:
            raise ValidationError("a trajectory needs at least one sample", field="t")
        if abs(t[0]) > 1e-12:
            raise ValidationError(f"t must start at 0, got {t[0]}", field="t")
        if t.shape[0] > 1 and np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0))
            raise ValidationError(f"t must be strictly increasing (t[{i}]={t[i]}, t[{i+1}]={t[i+1]})", field="t")
        object.__setattr__(self, "t", t)
        q = frozen_array(self.q, "q", shape=(t.shape[0], None), finite=False)
        n = q.shape[1]
        arrays = {"q": q}
        for f in ("qd", "qdd"):
            arrays[f] = frozen_array(getattr(self, f), f, shape=(t.shape[0], n), finite=False)
        names = _names(self.joint_names, n, "joint_names")
        for f, arr in arrays.items():
            bad = ~np.isfinite(arr)
            if bad.any():
                k, j = (int(v) for v in np.argwhere(bad)[0])
                raise ValidationError(f"{f} is NaN or inf for joint {names[j]} at sample {k} (t = {t[k]:.4g} s): "
                                      f"{arr[k, j]}", field=f, value=names[j])
            object.__setattr__(self, f, arr)
        object.__setattr__(self, "joint_names", names)

    @property
    def duration(self) -> float:
        """Duration in seconds."""
        return float(self.t[-1])

    def sample(self, t: float) -> np.ndarray:
        """Joint positions at time ``t`` (s), linearly interpolated, clamped to the ends."""
        t = min(max(t, 0.0), self.duration)
        return np.array([np.interp(t, self.t, self.q[:, j]) for j in range(self.q.shape[1])])


@dataclass(frozen=True)
class GripperCommand:
    """Move the fingers to ``width`` (m, opening between the pads) at ``speed`` (m/s) with at
    most ``force`` (N)."""

    width: float
    speed: float = 0.1
    force: float = 50.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "width", finite_float(self.width, "width", lo=0.0))
        object.__setattr__(self, "speed", finite_float(self.speed, "speed", lo=0.0))
        object.__setattr__(self, "force", finite_float(self.force, "force", lo=0.0))


@dataclass(frozen=True)
class PlanStep:
    """One step of a motion plan: either a trajectory or a gripper command, with a ``label``
    such as ``approach`` or ``close``."""

    label: str
    trajectory: JointTrajectory | None = None
    gripper: GripperCommand | None = None

    def __post_init__(self) -> None:
        if (self.trajectory is None) == (self.gripper is None):
            raise ValidationError("a plan step holds exactly one of trajectory or gripper", field="label")


@dataclass(frozen=True)
class MotionPlan:
    """An ordered sequence of :class:`PlanStep`; consecutive trajectories must join."""

    steps: tuple[PlanStep, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        steps = tuple(self.steps)
        for s in steps:
            if not isinstance(s, PlanStep):
                raise ValidationError("steps must be PlanStep objects", field="steps")
        object.__setattr__(self, "steps", steps)

    @property
    def trajectories(self) -> tuple[JointTrajectory, ...]:
        """The trajectories in order."""
        return tuple(s.trajectory for s in self.steps if s.trajectory is not None)

    @property
    def duration(self) -> float:
        """Summed trajectory duration (s), gripper motions excluded."""
        return float(sum(tr.duration for tr in self.trajectories))

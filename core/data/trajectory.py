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
class ContactGuard:
    """How a driver that senses contact runs a trajectory step (a guarded move, like a Sunrise
    motion with a force break condition).

    The step stops when the contact force at the wrist has changed by more than ``max_force``
    (N, magnitude, from the step's start). A stop at or after ``arrived_after`` (s into the
    trajectory: from then on the tool is within the planner's arrival tolerance of the step's
    end) means the step arrived, and the plan goes on from there. An earlier stop is a jam: the
    arm goes back along the path it came to the step's start and tries ``alternatives`` in
    order. Each is the rest of the plan from this step on: plain trajectories from the same
    start (e.g. a small shift of the held block), then a guarded trajectory (the insertion from
    there), then whatever follows an arrival. After a jam in an alternative the arm retraces
    all of it. When no alternative arrives, the arm is back at the step's start and the driver
    raises :class:`cell.core.errors.ContactJam`.
    """

    max_force: float
    arrived_after: float
    alternatives: tuple[tuple["PlanStep", ...], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_force", finite_float(self.max_force, "max_force", lo=0.0))
        object.__setattr__(self, "arrived_after", finite_float(self.arrived_after, "arrived_after", lo=0.0))
        alts = tuple(tuple(a) for a in self.alternatives)
        for k, alt in enumerate(alts):
            if not alt or not all(isinstance(s, PlanStep) for s in alt):
                raise ValidationError(f"alternative {k} must be a non-empty sequence of PlanStep", field="alternatives")
            j = guarded_index(alt)
            if j is None:
                raise ValidationError(f"alternative {k} has no guarded trajectory step", field="alternatives")
            if any(s.trajectory is None for s in alt[:j]):
                raise ValidationError(f"alternative {k} has a gripper step before its guarded step", field="alternatives")
            if alt[j].contact.alternatives:  # type: ignore[union-attr]
                raise ValidationError(f"alternative {k} has alternatives of its own; list them all on the "
                                      f"first guarded step", field="alternatives")
        object.__setattr__(self, "alternatives", alts)


def guarded_index(steps: tuple["PlanStep", ...]) -> int | None:
    """Index of the first guarded step in ``steps`` (None: none is)."""
    return next((j for j, s in enumerate(steps) if s.contact is not None), None)


@dataclass(frozen=True)
class PlanStep:
    """One step of a motion plan: either a trajectory or a gripper command, with a ``label``
    such as ``approach`` or ``close``. ``contact``: a trajectory step a driver that senses
    contact runs as a guarded move (:class:`ContactGuard`); others run it as a plain one."""

    label: str
    trajectory: JointTrajectory | None = None
    gripper: GripperCommand | None = None
    contact: ContactGuard | None = None

    def __post_init__(self) -> None:
        if (self.trajectory is None) == (self.gripper is None):
            raise ValidationError("a plan step holds exactly one of trajectory or gripper", field="label")
        if self.contact is not None:
            if self.trajectory is None:
                raise ValidationError("only a trajectory step can be guarded", field="contact")
            if not isinstance(self.contact, ContactGuard):
                raise ValidationError("contact must be a ContactGuard", field="contact")
            if self.contact.arrived_after > self.trajectory.duration + 1e-9:
                raise ValidationError(f"arrived_after {self.contact.arrived_after:.4g} s is past the trajectory's "
                                      f"end ({self.trajectory.duration:.4g} s)", field="contact")
            for k, alt in enumerate(self.contact.alternatives):
                first = alt[0].trajectory  # ContactGuard checked that it is one
                assert first is not None
                q0, q1 = self.trajectory.q[0], first.q[0]
                if q1.shape != q0.shape or np.max(np.abs(q1 - q0)) > 1e-6:
                    raise ValidationError(f"alternative {k} does not start where the guarded step starts",
                                          field="contact")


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

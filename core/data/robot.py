"""Joint state and joint limits of an arm (radians, rad/s, rad/s²)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np

from cell.core.data._check import finite_float, frozen_array
from cell.core.errors import ValidationError


def _names(names: Iterable[object], n: int, field: str) -> tuple[str, ...]:
    t = tuple(str(x) for x in names)
    if len(t) != n:
        raise ValidationError(f"{field}: {len(t)} joint names for {n} joints", field=field)
    if len(set(t)) != len(t):
        raise ValidationError(f"{field}: joint names are not unique", field=field)
    return t


@dataclass(frozen=True)
class JointState:
    """Measured joint positions ``q`` (rad) and velocities ``qd`` (rad/s) at ``timestamp`` (s)."""

    names: tuple[str, ...]
    q: np.ndarray
    qd: np.ndarray | None = None
    timestamp: float = 0.0

    def __post_init__(self) -> None:
        q = frozen_array(self.q, "q", shape=(None,))
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "names", _names(self.names, q.shape[0], "names"))
        if self.qd is not None:
            object.__setattr__(self, "qd", frozen_array(self.qd, "qd", shape=(q.shape[0],)))
        object.__setattr__(self, "timestamp", finite_float(self.timestamp, "timestamp"))


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits: positions ``lower`` / ``upper`` (rad), ``velocity`` (rad/s, > 0),
    ``acceleration`` (rad/s², > 0), in the order of ``names``."""

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def __post_init__(self) -> None:
        lo = frozen_array(self.lower, "lower", shape=(None,))
        n = lo.shape[0]
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "names", _names(self.names, n, "names"))
        for f in ("upper", "velocity", "acceleration"):
            object.__setattr__(self, f, frozen_array(getattr(self, f), f, shape=(n,)))
        if np.any(self.upper <= self.lower):
            raise ValidationError("every upper position limit must exceed the lower one", field="upper")
        if np.any(self.velocity <= 0) or np.any(self.acceleration <= 0):
            raise ValidationError("velocity and acceleration limits must be positive", field="velocity")

    @property
    def dof(self) -> int:
        """Number of joints."""
        return len(self.names)

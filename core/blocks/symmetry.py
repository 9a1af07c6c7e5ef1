"""Symmetries of the block shapes, in the form BOP's ``models_info.json`` uses.

A symmetry ``S`` (4×4, block frame, metres) maps the block's surface onto itself: the poses
``T_cam_block`` and ``T_cam_block · S`` look the same. Discrete symmetries exclude the identity
(as in BOP); a continuous symmetry is a rotation axis through ``offset`` (metres).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from cell.core.errors import ValidationError
from cell.core.geometry import make_transform, rot_axis_angle


def _frozen(a: object) -> np.ndarray:
    arr = np.array(a, dtype=np.float64)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ContinuousSymmetry:
    """Rotation about the unit ``axis`` (3,) through ``offset`` (3,) metres, block frame."""

    axis: np.ndarray
    offset: np.ndarray

    def __post_init__(self) -> None:
        axis = np.asarray(self.axis, dtype=np.float64)
        n = np.linalg.norm(axis)
        if axis.shape != (3,) or not n > 0:
            raise ValidationError("continuous symmetry axis must be a non-zero 3-vector", field="axis")
        object.__setattr__(self, "axis", _frozen(axis / n))
        object.__setattr__(self, "offset", _frozen(np.asarray(self.offset, dtype=np.float64).reshape(3)))

    def transform(self, angle: float) -> np.ndarray:
        """4×4 rotation by ``angle`` radians about the axis: t = offset − R·offset (BOP)."""
        R = rot_axis_angle(self.axis, angle)
        return make_transform(R, self.offset - R @ self.offset)


@dataclass(frozen=True, eq=False)
class Symmetries:
    """``discrete``: non-identity 4×4 transforms (metres); ``continuous``: rotation axes."""

    discrete: tuple[np.ndarray, ...] = ()
    continuous: tuple[ContinuousSymmetry, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "discrete", tuple(_frozen(S) for S in self.discrete))
        object.__setattr__(self, "continuous", tuple(self.continuous))

    def transforms(self, n_continuous: int = 36) -> list[np.ndarray]:
        """All symmetry transforms (4×4, metres), identity first: every discretised continuous
        rotation (``n_continuous`` steps of 2π/n per axis) times every element of
        {I} ∪ discrete, as ``bop_toolkit_lib.misc.get_symmetry_transformations`` builds them."""
        if n_continuous < 1:
            raise ValidationError("n_continuous must be ≥ 1", field="n_continuous", value=n_continuous)
        discrete = [np.eye(4)] + [np.array(S) for S in self.discrete]
        continuous: list[np.ndarray] = []
        for sym in self.continuous:
            continuous += [sym.transform(2.0 * np.pi * i / n_continuous) for i in range(n_continuous)]
        if not continuous:
            continuous = [np.eye(4)]
        return [C @ D for C in continuous for D in discrete]


def signed_permutations() -> list[np.ndarray]:
    """The 24 proper rotations that permute the coordinate axes (with signs), identity first."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            R = np.zeros((3, 3))
            for row, (col, s) in enumerate(zip(perm, signs)):
                R[row, col] = s
            if np.linalg.det(R) > 0:
                out.append(R)
    out.sort(key=lambda R: -np.trace(R))
    return out


def cuboid_symmetries(size: Sequence[float], *, keep_z: bool = False, tol: float = 1e-9) -> tuple[np.ndarray, ...]:
    """Non-identity rotations (4×4) mapping a centred box of edge lengths ``size`` onto itself.

    With ``keep_z`` only rotations that keep +z fixed are returned (for shapes whose top and
    bottom differ, e.g. a block with a hole or slot opening at the top). Callers must make sure
    the shape's other features respect the returned group; the tests check it on the meshes.
    """
    s = np.asarray(size, dtype=np.float64)
    out = []
    for R in signed_permutations()[1:]:
        if np.allclose(np.abs(R) @ s, s, atol=tol) and (not keep_z or R[2, 2] > 0.5):
            out.append(make_transform(R))
    return tuple(out)


def cylinder_symmetries() -> Symmetries:
    """A plain cylinder about z: continuous about z through the origin, plus the 180° flip
    about x."""
    flip = make_transform(np.diag([1.0, -1.0, -1.0]))
    return Symmetries(discrete=(flip,), continuous=(ContinuousSymmetry(np.array([0, 0, 1.0]), np.zeros(3)),))

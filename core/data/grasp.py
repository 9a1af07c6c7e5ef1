"""Output of the grasp stage: how the target block is held and where the hand goes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.core.data._check import finite_float
from cell.core.geometry import check_transform


@dataclass(frozen=True)
class Grasp:
    """A parallel-jaw grasp.

    ``T_world_tcp_grasp``: TCP pose at the grasp (world, metres). ``T_target_tcp``: the TCP in
    the target block's frame, i.e. how the block is held. ``T_world_tcp_place``: TCP pose at
    the assembly pose, ``T_world_assembly @ T_target_tcp``. ``width``: finger opening before
    closing (m); ``force``: closing force (N); ``score`` in [0, 1], higher is better.
    For a symmetric block ``T_target_tcp`` may be expressed in any symmetric copy of the
    block's frame: ``T_world_tcp_grasp = T_world_target · S · T_target_tcp`` for a symmetry S.
    """

    T_world_tcp_grasp: np.ndarray
    T_target_tcp: np.ndarray
    T_world_tcp_place: np.ndarray
    width: float
    force: float = 50.0
    score: float = 1.0

    def __post_init__(self) -> None:
        for name in ("T_world_tcp_grasp", "T_target_tcp", "T_world_tcp_place"):
            object.__setattr__(self, name, check_transform(getattr(self, name), name))
        object.__setattr__(self, "width", finite_float(self.width, "width", lo=0.0))
        object.__setattr__(self, "force", finite_float(self.force, "force", lo=0.0))
        object.__setattr__(self, "score", finite_float(self.score, "score", lo=0.0, hi=1.0))

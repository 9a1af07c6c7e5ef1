"""Plugin module of ``lanpose``: registers the pose stage. Cheap to import (no torch)."""

from __future__ import annotations

from cell.core.hookspecs import hookimpl


CELL_CONFORMANCE = {"pose": {
    "max_add_s": 0.1,
    "min_pass_rate": 0.5,
    # run strict: once better weights pass, the check reports it and this line must go
    "expected_failures": {"check_accuracy": "the shipped CPU-trained weights reach object ADD(-S)-0.1d of "
                                            "54.6 % on the val split (paper 98.09); see weights/MODEL_CARD.md"},
}}
"""What the shipped weights promise to ``cell plugins check lanpose --conformance``."""


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    """Register ("pose", "lanpose")."""
    from cell.plugins.pose.lanpose.config import LanPoseConfig
    from cell.plugins.pose.lanpose.estimator import LanPoseEstimator
    registry.add("pose", "lanpose", LanPoseEstimator, LanPoseConfig)

"""Plugin module of ``lanpose``: registers the pose stage. Cheap to import (no torch)."""

from __future__ import annotations

from cell.core.hookspecs import hookimpl


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    """Register ("pose", "lanpose")."""
    from cell.plugins.pose.lanpose.config import LanPoseConfig
    from cell.plugins.pose.lanpose.estimator import LanPoseEstimator
    registry.add("pose", "lanpose", LanPoseEstimator, LanPoseConfig)

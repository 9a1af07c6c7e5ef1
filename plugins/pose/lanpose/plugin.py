"""Plugin module of ``lanpose``: registers the pose stage. Cheap to import (no torch)."""

from __future__ import annotations

from cell.core.hookspecs import hookimpl


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    """Register ("pose", "lanpose")."""
    from cell.plugins.pose.lanpose.config import LanPoseConfig
    from cell.plugins.pose.lanpose.estimator import LanPoseEstimator
    registry.add("pose", "lanpose", LanPoseEstimator, LanPoseConfig)


@hookimpl
def cell_add_commands(groups):  # type: ignore[no-untyped-def]
    """``cell train pose``."""
    from cell.plugins.pose.lanpose import commands
    commands.add_commands(groups)

"""Eye-in-hand cameras: the RealSense D435i (:class:`RealSenseCamera`, pyrealsense2 imported
lazily) and a replay of recorded frames (:class:`ReplayCamera`)."""

from cell.plugins.hardware.realsense.camera import RealSenseCamera, RealSenseConfig
from cell.plugins.hardware.realsense.replay import ReplayCamera, ReplayConfig

__all__ = ["RealSenseCamera", "RealSenseConfig", "ReplayCamera", "ReplayConfig"]

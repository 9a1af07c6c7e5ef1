"""Robotiq 2F-140 gripper over Modbus RTU (:class:`RobotiqGripper`) and its pseudo-terminal
emulator (:mod:`.emulator`) for tests."""

from cell.plugins.hardware.robotiq.gripper import RobotiqConfig, RobotiqGripper

__all__ = ["RobotiqConfig", "RobotiqGripper"]

"""Robotiq 2F-140 gripper over Modbus RTU or Modbus TCP (:class:`RobotiqGripper`), its
pseudo-terminal emulator (:mod:`.emulator`) for tests, and the server side of the register
protocol (:mod:`.modbus`: PDU layer, loopback Modbus TCP server)."""

from cell.plugins.hardware.robotiq.gripper import RobotiqConfig, RobotiqGripper

__all__ = ["RobotiqConfig", "RobotiqGripper"]

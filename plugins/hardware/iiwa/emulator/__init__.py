"""The Sunrise controller side of FRI on loopback: session state machine, connection quality,
command checks, plants (kinematic or PyBullet) and fault injection. :mod:`.peripherals` (not
imported here) serves a PyBullet plant's gripper and camera/oracle to other processes."""

from cell.plugins.hardware.iiwa.emulator.controller import EmulatorConfig, EmulatorStats, ErrorCode, \
    SunriseEmulator, parse_controller_address, require_loopback
from cell.plugins.hardware.iiwa.emulator.faults import FaultConfig, parse_faults
from cell.plugins.hardware.iiwa.emulator.plant import KinematicPlant, Plant, PyBulletPlant
from cell.plugins.hardware.iiwa.emulator.quality import QualityMonitor, QualityThresholds

__all__ = ["EmulatorConfig", "EmulatorStats", "ErrorCode", "FaultConfig", "KinematicPlant", "Plant", "PyBulletPlant",
           "QualityMonitor", "QualityThresholds", "SunriseEmulator", "parse_controller_address", "parse_faults",
           "require_loopback"]

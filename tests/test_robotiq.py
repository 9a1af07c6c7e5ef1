"""The Robotiq 2F-140 driver against the Modbus RTU emulator on a pseudo-terminal: real bytes,
real CRC, every injected fault."""

from __future__ import annotations

import os
import select
import time

import pytest

pytest.importorskip("pymodbus")

from cell.core.data import GripperCommand
from cell.core.devices import DeviceNotFound, DeviceProtocolError, DeviceTimeout, GripperFault, GripperNotActivated
from cell.plugins.hardware.robotiq import RobotiqConfig, RobotiqGripper
from cell.plugins.hardware.robotiq import registers as reg
from cell.plugins.hardware.robotiq.emulator import EmulatorConfig, EmulatorFaults, RobotiqEmulator

CLOSE = GripperCommand(width=0.0, speed=0.25, force=20.0)
OPEN = GripperCommand(width=0.14, speed=0.25, force=20.0)


def _gripper(emu: RobotiqEmulator, **kw) -> RobotiqGripper:
    cfg = dict(port=emu.port, timeout=0.2, retries=1, activation_timeout=1.0, move_timeout=2.0)
    cfg.update(kw)
    return RobotiqGripper(RobotiqConfig(**cfg))


@pytest.fixture
def emu():
    with RobotiqEmulator(EmulatorConfig(activation_time=0.05, object_width=0.05)) as e:
        yield e


# --- pure register and CRC layer ---------------------------------------------------------------

def test_crc_matches_manual_examples() -> None:
    assert reg.with_crc(bytes.fromhex("090307D00001")).hex() == "090307d0000185cf"
    assert reg.with_crc(bytes.fromhex("091003E8000306000000000000"))[-2:].hex() == "7330"
    assert reg.with_crc(bytes.fromhex("091003E8000306010000000000"))[-2:].hex() == "72e1"
    assert reg.crc_ok(bytes.fromhex("090407D00003B1CE"))
    assert not reg.crc_ok(bytes.fromhex("090407D00003B1CF"))


def test_register_round_trip() -> None:
    r = reg.Request(act=True, gto=True, position=200, speed=128, force=30)
    assert r.registers() == [0x0900, 200, (128 << 8) | 30]
    assert reg.Request.from_registers(r.registers()) == r
    s = reg.Status(gact=1, ggto=1, gsta=3, gobj=2, gflt=0x0E, gpr=255, gpo=164, gcu=12)
    assert reg.Status.from_registers(s.registers()) == s
    assert s.activated and reg.fault_text(0x0E).startswith("major")


def test_unit_conversions() -> None:
    c = RobotiqConfig(open_count=3, closed_count=228)
    assert c.width_to_count(0.14) == 3 and c.width_to_count(0.0) == 228
    assert abs(c.count_to_width(c.width_to_count(0.05)) - 0.05) < 1e-3
    assert c.speed_to_request(1.0) == 255 and c.force_to_request(0.0) == 0


def test_raw_bytes_on_the_pty(emu: RobotiqEmulator) -> None:
    fd = os.open(emu.port, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, bytes.fromhex("090407D00003B1CE"))
        data = b""
        deadline = time.monotonic() + 1.0
        while len(data) < 11 and time.monotonic() < deadline:
            if select.select([fd], [], [], 0.05)[0]:
                data += os.read(fd, 64)
        assert data[:3] == bytes([9, 4, 6]) and reg.crc_ok(data[:11])
        os.write(fd, bytes.fromhex("090407D00003B1CF"))  # bad CRC: a slave stays silent
        assert not select.select([fd], [], [], 0.1)[0]
    finally:
        os.close(fd)


# --- driver against the emulator ------------------------------------------------------------------

def test_activate_grasp_and_release(emu: RobotiqEmulator) -> None:
    g = _gripper(emu)
    with g:
        assert not g.state().activated
        assert g.activate().activated
        st = g.move(CLOSE)
        assert st.object_detected and st.contact == "closing" and abs(st.width - 0.05) < 0.002
        st = g.move(OPEN)
        assert not st.object_detected and abs(st.width - 0.14) < 0.002


def test_closing_on_nothing_is_no_grasp() -> None:
    with RobotiqEmulator(EmulatorConfig(activation_time=0.02)) as emu, _gripper(emu) as g:
        g.activate()
        st = g.move(CLOSE)
        assert not st.object_detected and st.width < 0.002


def test_move_before_activation(emu: RobotiqEmulator) -> None:
    with _gripper(emu) as g, pytest.raises(GripperNotActivated, match="activate"):
        g.move(CLOSE)


def test_never_activates() -> None:
    with RobotiqEmulator(EmulatorConfig(activation_time=0.02), EmulatorFaults(never_activates=True)) as emu:
        with _gripper(emu) as g, pytest.raises(GripperNotActivated, match="fingers"):
            g.activate(timeout=0.2)


def test_activation_fault() -> None:
    with RobotiqEmulator(EmulatorConfig(activation_time=0.02), EmulatorFaults(activation_fault=True)) as emu:
        with _gripper(emu) as g, pytest.raises(GripperFault) as ei:
            g.activate()
        assert ei.value.code == 0x0D and "activation" in str(ei.value)


def test_fault_status_refuses_motion(emu: RobotiqEmulator) -> None:
    with _gripper(emu) as g:
        g.activate()
        emu.faults.fault_code = 0x0A
        st = g.state()
        assert st.fault_code == 0x0A and not st.object_detected
        with pytest.raises(GripperFault, match="24 V"):
            g.move(CLOSE)


def test_fault_during_grasp_is_never_a_grasp() -> None:
    faults = EmulatorFaults(fault_on_contact=0x0E)
    with RobotiqEmulator(EmulatorConfig(activation_time=0.02, object_width=0.06), faults) as emu, _gripper(emu) as g:
        g.activate()
        with pytest.raises(GripperFault) as ei:
            g.move(CLOSE)
        assert ei.value.code == 0x0E
        st = g.state()
        assert st.contact == "closing" and st.fault_code == 0x0E and not st.object_detected


def test_unplugged_gripper_times_out(emu: RobotiqEmulator) -> None:
    emu.faults.silent = True
    with pytest.raises(DeviceTimeout, match="24 V power") as ei:
        _gripper(emu).open()
    assert emu.port in str(ei.value)


def test_wrong_slave_id_times_out(emu: RobotiqEmulator) -> None:
    with pytest.raises(DeviceTimeout, match="slave 10"):
        _gripper(emu, device_id=10).open()


def test_dropped_requests_are_retried(emu: RobotiqEmulator) -> None:
    emu.faults.drop_every = 3
    with _gripper(emu, retries=2) as g:
        g.activate()
        assert g.move(CLOSE).object_detected


def test_crc_errors_are_reported(emu: RobotiqEmulator) -> None:
    with _gripper(emu) as g:
        emu.faults.corrupt_crc_every = 1
        with pytest.raises(DeviceProtocolError, match="CRC"):
            g.state()
        assert g.bad_crc >= 1


def test_wrong_serial_port() -> None:
    with pytest.raises(DeviceNotFound, match="does not exist"):
        RobotiqGripper(RobotiqConfig(port="/dev/ttyUSB-cell-missing")).open()


# --- Modbus TCP transport (the same registers behind an MBAP header) ------------------------------

def test_modbus_tcp_transport_against_the_register_model() -> None:
    """The driver over Modbus TCP against :class:`ModbusTcpServer` serving the emulator's
    gripper model: activation, grasp, release; a wrong unit id is the gateway's exception."""
    from cell.plugins.hardware.robotiq.modbus import ModbusTcpServer
    emu = RobotiqEmulator(EmulatorConfig(activation_time=0.05, object_width=0.05))  # model only, no pty thread
    try:
        with ModbusTcpServer(emu, port=0) as server:
            host, port = server.address
            g = RobotiqGripper(RobotiqConfig(transport="tcp", host=host, tcp_port=port, timeout=0.5, retries=1,
                                             activation_timeout=1.0, move_timeout=2.0))
            with g:
                assert not g.state().activated
                assert g.activate().activated
                st = g.move(CLOSE)
                assert st.object_detected and st.contact == "closing" and abs(st.width - 0.05) < 0.002
                st = g.move(OPEN)
                assert not st.object_detected and abs(st.width - 0.14) < 0.002
            assert server.requests > 5
            wrong = RobotiqGripper(RobotiqConfig(transport="tcp", host=host, tcp_port=port, device_id=10, timeout=0.5,
                                                 retries=0))
            with pytest.raises(DeviceProtocolError, match="exception"):
                wrong.open()
    finally:
        emu.close()


def test_modbus_tcp_is_loopback_unless_allowed() -> None:
    from cell.core.errors import ConfigError
    from cell.plugins.hardware.robotiq.modbus import ModbusTcpServer
    with pytest.raises(ConfigError, match="loopback"):
        ModbusTcpServer(None, host="0.0.0.0")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="allow_remote"):
        RobotiqGripper(RobotiqConfig(transport="tcp", host="192.0.2.7", tcp_port=502))
    RobotiqGripper(RobotiqConfig(transport="tcp", host="192.0.2.7", tcp_port=502, allow_remote=True))  # allowed
    import socket
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    free = s.getsockname()[1]
    s.close()  # nothing listens there now
    with pytest.raises(DeviceNotFound, match="no Modbus TCP server"):
        RobotiqGripper(RobotiqConfig(transport="tcp", host="127.0.0.1", tcp_port=free, timeout=0.3, retries=0)).open()

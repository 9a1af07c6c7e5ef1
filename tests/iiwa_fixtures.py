"""Fixtures of the iiwa / FRI tests: a Sunrise emulator on loopback and an FRI client
connected to it, on real UDP sockets. Import the fixtures into a test module with
``from tests.iiwa_fixtures import *`` (or by name).

The machine running the suite may be shared with training jobs, so the fixtures use SCHED_FIFO
where the OS allows it, a receive timeout of 1 s, and quality thresholds more tolerant than the
emulator's defaults (:data:`TEST_QUALITY`); the strict figures come from benchmarks/bench_fri.py.
"""

from __future__ import annotations

import pytest

from cell.core.robot.limits import iiwa14_limits
from cell.core.safety.guard import SafetyGuard
from cell.plugins.hardware.iiwa.client import FriClient, FriClientConfig
from cell.plugins.hardware.iiwa.emulator import EmulatorConfig, KinematicPlant, QualityThresholds, SunriseEmulator
from cell.plugins.hardware.iiwa.fri_schema import SessionState

from cell.plugins.hardware.iiwa.emulator.quality import TOLERANT

TEST_QUALITY: QualityThresholds = TOLERANT
"""Tolerant of scheduler hiccups on a loaded CI machine; 30 % loss is still below GOOD."""
RT_PRIORITY = 20


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (for a process that binds it itself)."""
    import socket
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def make_pair(**emu_kw):  # type: ignore[no-untyped-def]
    """Start a client (ephemeral port) and an emulator sending to it; returns (client, emulator)."""
    client = FriClient(FriClientConfig(port=0, receive_timeout=1.0, realtime_priority=RT_PRIORITY),
                       SafetyGuard(iiwa14_limits())).start()
    kw = dict(client_port=client.address[1], quality=TEST_QUALITY, realtime_priority=RT_PRIORITY)
    kw.update(emu_kw)
    plant = kw.pop("plant", None) or KinematicPlant()
    emu = SunriseEmulator(EmulatorConfig(**kw), plant).start()
    return client, emu


@pytest.fixture()
def fri_pair():  # type: ignore[no-untyped-def]
    """(client, emulator), session opened; both stopped afterwards."""
    client, emu = make_pair()
    yield client, emu
    emu.close()
    client.stop()


@pytest.fixture()
def commanding(fri_pair):  # type: ignore[no-untyped-def]
    """(client, emulator) with the overlay started and COMMANDING_ACTIVE reached."""
    client, emu = fri_pair
    assert emu.wait_for_state(SessionState.MONITORING_READY, 5.0), emu.events
    emu.start_overlay()
    assert client.wait_for_state((SessionState.COMMANDING_ACTIVE,), 5.0), emu.events
    return client, emu


@pytest.fixture()
def sunrise():  # type: ignore[no-untyped-def]
    """A bare emulator (kinematic plant) sending to a free loopback port, for raw-socket tests.
    Yields (emulator, client_socket)."""
    import socket
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(1.0)
    emu = SunriseEmulator(EmulatorConfig(client_port=sock.getsockname()[1], quality=TEST_QUALITY,
                                         realtime_priority=RT_PRIORITY)).start()
    yield emu, sock
    emu.close()
    sock.close()


@pytest.fixture()
def restore_logging():  # type: ignore[no-untyped-def]
    """Restore structlog's configuration after a test that runs ``cell`` in-process (its
    logging set-up binds the test's captured stderr, which is closed afterwards)."""
    import structlog
    old = structlog.get_config()
    yield
    structlog.configure(**old)

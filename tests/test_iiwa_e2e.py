"""Two processes on real loopback sockets: ``cell --plugins iiwa emulate sunrise --plant
pybullet`` runs as a subprocess (FRI over UDP, the simulated Robotiq over Modbus TCP, camera
and oracle over the sim service), and an episode with oracle-grounding, oracle-pose and the
iiwa driver runs here through the CLI against it. Also: the Modbus TCP server answers the
Robotiq register protocol, the sim service binds loopback only and rejects malformed requests
with typed errors, and the driver's sim-service configuration is validated."""

from __future__ import annotations

import json
import select
import socket
import struct
import subprocess
import sys
import time

import pytest

from cell.core.errors import ConfigError, NotConnected
from cell.plugins.hardware.iiwa.driver import IiwaConfig, IiwaDriver
from cell.plugins.hardware.iiwa.simservice import MAGIC, SimClient, SimService, SimServiceError
from cell.plugins.hardware.robotiq import registers as reg

from iiwa_fixtures import RT_PRIORITY, free_udp_port, restore_logging  # noqa: F401



@pytest.fixture(scope="module")
def emulator(tmp_path_factory):  # type: ignore[no-untyped-def]
    """The emulator process (ports chosen by the OS and parsed from its ``ready`` line);
    yields the ready announcement. Stopped with SIGINT afterwards."""
    client_port = free_udp_port()
    log_path = tmp_path_factory.mktemp("emulator") / "stderr.log"
    cmd = [sys.executable, "-m", "cell.core.cli.main", "--plugins", "iiwa", "emulate", "sunrise", "--plant", "pybullet",
           "--port", str(client_port), "--sim-port", "0", "--gripper-port", "0", "--quality", "simulation",
           "--rt-priority", str(RT_PRIORITY), "--seconds", "300", "--json"]
    with open(log_path, "w") as log_file:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log_file, text=True)
    try:
        deadline = time.monotonic() + 90.0
        line = ""
        while time.monotonic() < deadline and proc.poll() is None:
            if select.select([proc.stdout], [], [], 0.5)[0]:
                line = proc.stdout.readline()
                break
        assert line, f"no ready line from the emulator (rc {proc.poll()}): {log_path.read_text()[-2000:]}"
        ready = json.loads(line)
        assert ready["event"] == "ready" and ready["fri"]["client_port"] == client_port
        ready["log"] = log_path
        yield ready
    finally:
        proc.send_signal(2)  # SIGINT: the emulator stops cleanly and prints its statistics
        try:
            out, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    last = json.loads(out.strip().splitlines()[-1])
    assert last["event"] == "stopped" and last["sent"] > 0


def _listening_address(port: int) -> str | None:
    """The local address (hex, as /proc/net/tcp writes it) of the TCP socket listening on ``port``."""
    with open("/proc/net/tcp") as f:
        for row in f.readlines()[1:]:
            local, state = row.split()[1], row.split()[3]
            addr, p = local.split(":")
            if int(p, 16) == port and state == "0A":
                return addr
    return None


def test_announced_ports_are_loopback_only(emulator):  # type: ignore[no-untyped-def]
    for what in ("sim_service", "gripper"):
        svc = emulator[what]
        assert svc["host"] == "127.0.0.1" and svc["port"] > 0
        assert _listening_address(svc["port"]) == "0100007F", what  # bound to 127.0.0.1, not 0.0.0.0
    assert emulator["gripper"] == {"protocol": "modbus-tcp", "host": "127.0.0.1", "port": emulator["gripper"]["port"],
                                   "unit": reg.SLAVE_ID}


def _mbap(sock: socket.socket, tid: int, unit: int, pdu: bytes) -> bytes:
    sock.sendall(struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu)
    head = b""
    while len(head) < 7:
        head += sock.recv(7 - len(head))
    rtid, pid, length, runit = struct.unpack(">HHHB", head)
    assert (rtid, pid, runit) == (tid, 0, unit)
    body = b""
    while len(body) < length - 1:
        body += sock.recv(length - 1 - len(body))
    return body


def test_modbus_tcp_gripper_answers_the_robotiq_register_protocol(emulator):  # type: ignore[no-untyped-def]
    g = emulator["gripper"]
    with socket.create_connection((g["host"], g["port"]), timeout=5.0) as s:
        rep = _mbap(s, 1, 9, struct.pack(">BHH", 4, reg.INPUT_ADDRESS, 3))       # read the status
        assert rep[:2] == bytes([4, 6])
        status = reg.Status.from_registers(list(struct.unpack(">3H", rep[2:])))
        assert status.gpo <= 255 and status.gflt in reg.FAULTS
        rep = _mbap(s, 2, 9, struct.pack(">BHH", 3, reg.OUTPUT_ADDRESS, 3))       # read back the request
        assert rep[:2] == bytes([3, 6])
        assert _mbap(s, 3, 9, struct.pack(">BHH", 4, 0x0000, 3)) == bytes([0x84, 0x02])   # illegal address
        assert _mbap(s, 4, 9, struct.pack(">BHH", 1, 0x0000, 1)) == bytes([0x81, 0x01])   # illegal function
        assert _mbap(s, 5, 10, struct.pack(">BHH", 4, reg.INPUT_ADDRESS, 3)) == bytes([0x84, 0x0B])  # other unit
        # function 16: reset (rACT 0), then activate with a go-to at once: the request is echoed and
        # the gripper reports the priority fault 0x05 (action delayed until the activation completes)
        def write(tid: int, r: reg.Request) -> bytes:
            return _mbap(s, tid, 9, struct.pack(">BHHB3H", 16, reg.OUTPUT_ADDRESS, 3, 6, *r.registers()))
        assert write(6, reg.Request(act=False)) == struct.pack(">BHH", 16, reg.OUTPUT_ADDRESS, 3)
        req = reg.Request(act=True, gto=True, position=100, speed=200, force=50)
        assert write(7, req) == struct.pack(">BHH", 16, reg.OUTPUT_ADDRESS, 3)
        echo = _mbap(s, 8, 9, struct.pack(">BHH", 3, reg.OUTPUT_ADDRESS, 3))
        assert reg.Request.from_registers(list(struct.unpack(">3H", echo[2:]))) == req
        st = reg.Status.from_registers(list(struct.unpack(">3H", _mbap(s, 9, 9, struct.pack(
            ">BHH", 4, reg.INPUT_ADDRESS, 3))[2:])))
        assert st.gflt == 0x05 and st.gsta in (reg.GSTA_ACTIVATING, reg.GSTA_ACTIVE) and st.gpr == 100
        assert _mbap(s, 10, 9, struct.pack(">BHHB", 16, reg.OUTPUT_ADDRESS, 2, 4) + b"\0" * 4) == bytes([0x90, 0x02])
    # the real driver over Modbus TCP: activate, close on nothing (no grasp), open again
    from cell.core.data import GripperCommand
    from cell.plugins.hardware.robotiq import RobotiqConfig, RobotiqGripper
    grip = RobotiqGripper(RobotiqConfig(transport="tcp", host=g["host"], tcp_port=g["port"], timeout=1.0,
                                        activation_timeout=10.0, move_timeout=60.0))
    with grip:
        assert grip.activate().activated
        st = grip.move(GripperCommand(width=0.10, speed=0.25, force=20.0))
        assert not st.object_detected and abs(st.width - 0.10) < 2e-3   # the simulated fingers measured 100 mm
        st = grip.move(GripperCommand(width=0.14, speed=0.25, force=20.0))
        assert abs(st.width - 0.14) < 2e-3


def _raw_request(sock: socket.socket, header: bytes, payload: bytes = b"", magic: bytes = MAGIC) -> dict | None:
    sock.sendall(struct.pack(">4sII", magic, len(header), len(payload)) + header + payload)
    return _read_reply(sock)


def _closed(sock: socket.socket) -> bool:
    """The peer closed the connection (EOF, or a reset because our unread bytes were dropped)."""
    try:
        return sock.recv(1) == b""
    except ConnectionResetError:
        return True


def _read_reply(sock: socket.socket) -> dict | None:
    pre = b""
    while len(pre) < 12:
        chunk = sock.recv(12 - len(pre))
        if not chunk:
            return None
        pre += chunk
    m, hlen, plen = struct.unpack(">4sII", pre)
    assert m == MAGIC and plen == 0
    body = b""
    while len(body) < hlen:
        body += sock.recv(hlen - len(body))
    return json.loads(body)


def test_sim_service_rejects_malformed_requests_with_typed_errors(emulator):  # type: ignore[no-untyped-def]
    svc = emulator["sim_service"]
    with socket.create_connection((svc["host"], svc["port"]), timeout=10.0) as s:
        rep = _raw_request(s, b"{not json")
        assert rep["ok"] is False and rep["error"]["code"] == "malformed"
        rep = _raw_request(s, b"[1, 2]")
        assert rep["error"]["code"] == "malformed"
        rep = _raw_request(s, json.dumps({"v": 99, "id": 1, "op": "hello"}).encode())
        assert rep["error"]["code"] == "version" and rep["id"] == 1
        rep = _raw_request(s, json.dumps({"v": 1, "id": 2, "op": "hello"}).encode())   # the connection survived
        assert rep["ok"] and rep["result"]["protocol"] == "cell-sim" and rep["result"]["plant"] == "pybullet"
        assert rep["result"]["fri_client_port"] == emulator["fri"]["client_port"]
        rep = _raw_request(s, b"{}", magic=b"HTTP")                                    # not this protocol
        assert rep["error"]["code"] == "bad_frame"
        assert _closed(s)                                                              # and closed
    client = SimClient(svc["host"], svc["port"], timeout=30.0)
    try:
        hello = client.connect()
        assert hello.gripper_port == emulator["gripper"]["port"]
        with pytest.raises(SimServiceError) as ei:
            client.request("teleport_blocks")
        assert ei.value.code == "unknown_op"
        with pytest.raises(SimServiceError) as ei:
            client.request("reset", seed="four")
        assert ei.value.code == "bad_args"
        with pytest.raises(SimServiceError) as ei:
            client.request("identify", grounding={"target": 1})
        assert ei.value.code == "bad_args"
        with pytest.raises(SimServiceError) as ei:
            client.request("true_grounding", width=0, height=480)
        assert ei.value.code == "bad_args"
    finally:
        client.close()
    with socket.create_connection((svc["host"], svc["port"]), timeout=10.0) as s:   # oversized request
        s.sendall(struct.pack(">4sII", MAGIC, 2, 1 << 30))                            # a 1 GiB payload announced
        rep = _read_reply(s)
        assert rep is not None and rep["error"]["code"] == "bad_frame"
        assert _closed(s)


def test_sim_service_and_client_refuse_non_loopback():
    for host in ("0.0.0.0", "192.0.2.10", "example.org"):
        with pytest.raises(ConfigError, match="loopback"):
            SimService({}, host=host)
        with pytest.raises(ConfigError, match="loopback"):
            SimClient(host, 30300)
    with pytest.raises(ConfigError, match="sim_host"):
        IiwaConfig(sim_port=30300, sim_host="192.0.2.10").validate()
    with pytest.raises(ConfigError, match="exclude"):
        IiwaConfig(sim_port=30300, emulate="pybullet").validate()
    with pytest.raises(ConfigError, match="fixed port"):
        IiwaConfig(sim_port=30300, port=0).validate()
    with pytest.raises(ConfigError, match="host:port"):
        IiwaConfig(gripper="robotiq", robotiq_tcp="127.0.0.1").validate()
    with pytest.raises(ConfigError, match="real = true"):
        IiwaConfig(gripper="robotiq", robotiq_tcp="192.0.2.10:502").validate()
    IiwaConfig(gripper="robotiq", robotiq_tcp="192.0.2.10:502", real=True, host="192.170.10.2",
               bind_host="192.170.10.1").validate()


def test_driver_checks_it_talks_to_the_right_emulator(emulator):  # type: ignore[no-untyped-def]
    wrong = emulator["fri"]["client_port"] + 1
    drv = IiwaDriver(IiwaConfig(port=wrong, sim_port=emulator["sim_service"]["port"]))
    with pytest.raises(ConfigError, match=f"--port {wrong}"):
        drv.setup()
    free = free_udp_port()
    with pytest.raises(NotConnected, match="no sim service"):
        IiwaDriver(IiwaConfig(port=emulator["fri"]["client_port"], sim_port=free)).setup()


def test_two_process_episode_through_the_cli(emulator, tmp_path, capsys, restore_logging):  # type: ignore[no-untyped-def]
    """`cell run --plugins oracle-grounding,oracle-pose,iiwa` against the emulator process."""
    from cell.core.cli.main import main
    from cell.plugins.hardware.iiwa.emulator import registry
    port, sim_port = emulator["fri"]["client_port"], emulator["sim_service"]["port"]
    # As in the in-process end-to-end test: a scheduler stall on a loaded 2-core machine can make
    # the emulated controller end the overlay (the documented reaction; the arm holds). Such a
    # timing abort is retried twice; any other failure fails at once.
    for _attempt in range(3):
        out_dir = tmp_path / f"ep{_attempt}"
        rc = main(["run", "--plugins", "oracle-grounding,oracle-pose,iiwa", "--seed", "4", "--json", "--out",
                   str(out_dir), "--set", f"iiwa.port={port}", "--set", f"iiwa.sim_port={sim_port}",
                   "--set", f"iiwa.realtime_priority={RT_PRIORITY}"])
        res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        if rc == 0 or "the controller ended the overlay" not in (res.get("error") or ""):
            break
    assert rc == 0 and res["success"], res
    assert registry.find(port) is None  # no emulator in this process: everything came over sockets
    assert res["failure_stage"] is None and res["error"] is None
    assert res["plugins"] == {"grounding": "oracle-grounding", "pose": "oracle-pose", "grasp": "pinocchio",
                              "motion": "pinocchio", "driver": "iiwa"}
    assert list(res["stages"]) == ["capture", "grounding", "pose", "grasp", "motion", "execute", "verify"]
    assert all(s["ok"] for s in res["stages"].values())
    assert 0.0 <= res["assembly_error_mm"] < 5.0 and res["rotation_error_deg"] >= 0.0
    assert res["instruction"] and res["seed"] == 4
    assert set(res["task"]) == {"target_id", "base_id", "action"}
    assert res["target_id"] == res["task"]["target_id"] and res["base_id"] == res["task"]["base_id"]
    saved = json.loads((out_dir / "result.json").read_text())
    assert saved["success"] is True and saved["assembly_error_mm"] == pytest.approx(res["assembly_error_mm"])
    # the gripper was driven over Modbus TCP: activated, and the last request was the release (open)
    g = emulator["gripper"]
    with socket.create_connection((g["host"], g["port"]), timeout=5.0) as s:
        st = reg.Status.from_registers(list(struct.unpack(">3H", _mbap(s, 9, 9, struct.pack(
            ">BHH", 4, reg.INPUT_ADDRESS, 3))[2:])))
    assert st.activated and st.gflt == 0 and st.gobj != reg.GOBJ_CONTACT_CLOSING


def test_emulator_process_without_pybullet_refuses_peripheral_ports(capsys, restore_logging):
    from cell.core.cli.main import main
    rc = main(["--plugins", "iiwa", "emulate", "sunrise", "--plant", "kinematic", "--sim-port", "0", "--seconds", "0.1"])
    assert rc == 2 and "--plant pybullet" in capsys.readouterr().err


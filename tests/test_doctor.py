"""`cell doctor` and the iiwa driver's composition with the real-device classes: the Robotiq
emulator on a pty, a replayed camera, the hand-eye from config, and the typed errors for a
wrong port, an uncalibrated camera and a camera that stops sending."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymodbus")

from cell.core.cli.main import main
from cell.core.data import GripperCommand
from cell.core.devices import CameraNotCalibrated, DeviceTimeout, GripperFault
from cell.core.recording import FrameWriter
from cell.core.data import CameraIntrinsics
from cell.core.robot.description import default_T_flange_cam
from cell.plugins.hardware.devices import flange_pose
from cell.plugins.hardware.robotiq.emulator import EmulatorConfig, RobotiqEmulator

# an in-process kinematic Sunrise emulator, lenient timing for a busy machine
IIWA = ["--set", "iiwa.emulate=\"kinematic\"", "--set", "iiwa.port=0", "--set", "iiwa.receive_timeout=30.0",
        "--set", "iiwa.emulator_quality=\"simulation\""]


@pytest.fixture
def frames(tmp_path: Path) -> Path:
    w = FrameWriter(tmp_path / "rec", CameraIntrinsics(61.0, 61.0, 32.0, 24.0, 64, 48), source="test")
    for i in range(2):
        w.add(np.full((48, 64, 3), 40 * i, np.uint8), np.full((48, 64), 0.5, np.float32), float(i))
    w.close()
    return tmp_path / "rec"


@pytest.fixture
def gripper_emu():
    with RobotiqEmulator(EmulatorConfig(activation_time=0.02, object_width=0.04)) as e:
        yield e


def _doctor(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict]:
    rc = main(["doctor", "--json", *args])
    return rc, json.loads(capsys.readouterr().out)


def test_doctor_simulated_cell(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out = _doctor(["--plugins", "pybullet"], capsys)
    assert rc == 0 and out["ok"] and out["driver"] == "pybullet"
    assert {c["name"] for c in out["checks"]} == {"arm", "camera", "calibration"}


def test_doctor_without_a_driver(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("CELL_PLUGINS", raising=False)
    rc, out = _doctor([], capsys)
    assert rc == 1 and not out["ok"] and "--plugins" in out["checks"][0]["fix"]


def test_doctor_real_devices_uncalibrated(gripper_emu: RobotiqEmulator, frames: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    rc, out = _doctor(["--plugins", "iiwa", *IIWA, "--set", "iiwa.gripper=\"robotiq\"", "--set",
                       f"iiwa.robotiq_port=\"{gripper_emu.port}\"", "--set", "iiwa.camera=\"replay\"",
                       "--set", f"iiwa.replay_path=\"{frames}\""], capsys)
    checks = {c["name"]: c for c in out["checks"]}
    assert rc == 1 and checks["arm"]["ok"] and checks["gripper"]["ok"] and checks["camera"]["ok"]
    assert not checks["gripper activation"]["ok"]  # doctor never activates (the fingers would move)
    assert not checks["calibration"]["ok"] and "cell calibrate hand-eye" in checks["calibration"]["fix"]
    assert gripper_emu.request.act is False  # nothing was written that moves the fingers


def test_doctor_wrong_serial_port(frames: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out = _doctor(["--plugins", "iiwa", *IIWA, "--set", "iiwa.gripper=\"robotiq\"", "--set",
                       "iiwa.robotiq_port=\"/dev/ttyUSB-cell-missing\"", "--set", "iiwa.camera=\"none\""], capsys)
    checks = {c["name"]: c for c in out["checks"]}
    assert rc == 1 and "does not exist" in checks["gripper"]["detail"] and checks["gripper"]["fix"]
    assert not checks["camera"]["ok"]


def test_iiwa_composed_with_real_devices(gripper_emu: RobotiqEmulator, frames: Path) -> None:
    from cell.plugins.hardware.iiwa.driver import IiwaConfig, IiwaDriver

    cfg = IiwaConfig(emulate="kinematic", port=0, receive_timeout=30.0, emulator_quality="simulation",
                     gripper="robotiq", robotiq_port=gripper_emu.port, camera="replay", replay_path=str(frames))
    with IiwaDriver(cfg) as drv:  # setup activates the gripper
        assert drv.gripper(GripperCommand(0.0, 0.2, 20.0)) is True
        with pytest.raises(CameraNotCalibrated, match="cell calibrate hand-eye"):
            drv.capture()
        assert drv.capture_image().rgb.shape == (48, 64, 3)
        assert drv.gripper(GripperCommand(0.14, 0.2, 20.0)) is False
        gripper_emu.faults.fault_code = 0x0E
        with pytest.raises(GripperFault, match="overcurrent"):
            drv.gripper(GripperCommand(0.0, 0.2, 20.0))
        assert drv.holding is False  # a faulted gripper never reports a grasp
        gripper_emu.faults.fault_code = 0
    X = default_T_flange_cam()
    with IiwaDriver(replace(cfg, hand_eye=tuple(X.reshape(-1)))) as drv:
        q = drv.joint_state().q
        obs = drv.capture()
        assert np.allclose(obs.camera.T_world_cam, flange_pose(q) @ X, atol=1e-4)
        from cell.plugins.hardware.realsense import ReplayCamera, ReplayConfig
        drv.devices.camera = ReplayCamera(ReplayConfig(str(frames), loop=False))
        drv.devices.camera.open()
        drv.capture_image(), drv.capture_image()
        with pytest.raises(DeviceTimeout):  # the camera stopped sending
            drv.capture_image()
        assert np.allclose(drv.joint_state().q, q, atol=1e-4)  # the arm never moved (plant noise ~1e-5)

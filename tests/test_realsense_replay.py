"""Recorded frames: `cell record-frames` from the simulated driver, replayed by the replay
camera with their intrinsics, depth and timestamps; the RealSense path fails with typed errors
when no camera (or no pyrealsense2) is there."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cell.core.cli.main import main
from cell.core.data import CameraIntrinsics
from cell.core.devices import DeviceNotFound, DeviceTimeout
from cell.core.recording import FrameWriter, Recording
from cell.plugins.hardware.realsense import RealSenseCamera, RealSenseConfig, ReplayCamera, ReplayConfig


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "frames"
    assert main(["record-frames", "--plugins", "pybullet", "--frames", "2", "--out", str(out), "--json"]) == 0
    return out


def test_record_frames_writes_a_recording(recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = json.loads((recording / "recording.json").read_text())
    assert doc["format"] == "cell-frames/1" and doc["source"] == "pybullet" and len(doc["frames"]) == 2
    assert doc["intrinsics"] == {"fx": 610.0, "fy": 610.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480}
    f0 = doc["frames"][0]
    assert len(f0["T_world_cam"]) == 16 and len(f0["q"]) == 7


def test_replay_serves_recorded_frames(recording: Path) -> None:
    cam = ReplayCamera(ReplayConfig(str(recording)))
    with cam:
        assert cam.intrinsics == CameraIntrinsics(610.0, 610.0, 320.0, 240.0, 640, 480)
        a, b = cam.read(), cam.read()
        assert a.rgb.shape == (480, 640, 3) and a.rgb.dtype == np.uint8
        assert a.depth is not None and a.depth.dtype == np.float32 and a.depth.shape == (480, 640)
        assert 0.2 < float(np.median(a.depth[a.depth > 0])) < 2.0
        assert (a.index, b.index) == (0, 1)
        with pytest.raises(DeviceTimeout, match="ended after 2 frames"):
            cam.read()
    assert ReplayCamera(ReplayConfig(str(recording))).checks()[0].ok


def test_round_trip_precision(tmp_path: Path) -> None:
    k = CameraIntrinsics(612.4, 610.6, 314.75, 238.28, 64, 48)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = rng.uniform(0.2, 3.0, (48, 64)).astype(np.float32)
    depth[:5] = 0.0
    w = FrameWriter(tmp_path, k, source="test")
    w.add(rgb, depth, 1.25)
    w.close()
    rec = Recording(tmp_path)
    f = rec.frame(0)
    assert rec.intrinsics == k and f.timestamp == 1.25 and f.T_world_cam is None
    assert np.array_equal(f.rgb, rgb)
    assert np.max(np.abs(f.depth - depth)) <= 0.5e-4 + 1e-7 and np.all(f.depth[:5] == 0)
    cam = ReplayCamera(ReplayConfig(str(tmp_path), loop=True))
    with cam:
        assert cam.read().index == 0 and cam.read().index == 0  # loops


def test_missing_recording_is_a_typed_error(tmp_path: Path) -> None:
    with pytest.raises(DeviceNotFound, match="record-frames"):
        ReplayCamera(ReplayConfig(str(tmp_path / "nope"))).open()
    with pytest.raises(DeviceNotFound, match="no recording folder"):
        ReplayCamera(ReplayConfig("")).open()


def test_realsense_without_a_camera_says_what_to_check() -> None:
    cam = RealSenseCamera(RealSenseConfig(frame_timeout=0.5, warmup_frames=0))
    try:
        cam.open()
    except DeviceNotFound as exc:
        assert "pyrealsense2" in str(exc) or "USB" in str(exc)
    else:  # pragma: no cover - a real camera is attached
        cam.close()
        pytest.skip("a RealSense camera is connected")
    check = cam.checks()[0]
    assert not check.ok and check.fix

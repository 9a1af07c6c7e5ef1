"""``cell run --record FILE.mp4``: a real (PyBullet) episode writes an H.264 MP4 (what browsers
play) with the eye-in-hand and third-person views side by side, frames during execution, and the
grounded boxes and estimated poses drawn on the eye-in-hand panel before the arm moves."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

PLUGINS = "oracle-grounding,oracle-pose,pybullet"


def test_run_record_writes_a_readable_mp4(tmp_path: Path) -> None:
    video = tmp_path / "ep.mp4"
    out = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "run", "--plugins", PLUGINS, "--seed", "5",
                          "--record", str(video)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    cap = cv2.VideoCapture(str(video))
    assert cap.isOpened()
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    assert (w, h) == (640, 304)
    assert n > 60, n   # stage holds + ≥ 3 s of execution at 10 frames per simulated second
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    assert len(frames) == n
    # the third-person panel changes while the arm moves; the eye-in-hand panel too
    third = np.array([f[36:276, 320:].astype(np.int16) for f in frames])
    eye = np.array([f[36:276, :320].astype(np.int16) for f in frames])
    assert np.abs(third[-1] - third[0]).mean() > 2.0
    assert np.abs(eye[n // 2] - eye[0]).mean() > 2.0
    # the instruction band carries text (bright pixels) in every frame
    assert all((f[:36] > 128).any() for f in frames)
    import av
    with av.open(str(video)) as c:
        assert c.streams.video[0].codec_context.name == "h264"
    # the target's box is drawn in green (BGR 80, 220, 80) after grounding, and gone in the last frame
    green = [int((np.abs(f[36:276, :320].astype(int) - (80, 220, 80)).max(axis=2) < 40).sum()) for f in frames]
    assert max(green) > 100 and green[-1] < max(green) / 4, green

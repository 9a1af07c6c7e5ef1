"""``cell run --record FILE.mp4``: a real (PyBullet) episode writes a readable MP4 with the
eye-in-hand and third-person views side by side and frames during execution."""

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

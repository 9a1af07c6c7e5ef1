"""Latency of the mdetr grounder: one 640×480 RGB image + one instruction → target and base
boxes (resize, text encoding, network, role assignment), median over N runs on this CPU.

    python benchmarks/bench_mdetr.py [--runs 50] [--threads 2] [--weights FILE] [--uncached-text]

The text encoder caches features of repeated texts; by default each run uses a new instruction
(a counter appended) so the language model runs every time, as for a fresh command.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--weights", default="")
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()

    import torch

    from cell.core.data import Camera, CameraIntrinsics, Observation
    from cell.core.errors import GroundingError
    from cell.plugins.grounding.mdetr.config import MdetrConfig
    from cell.plugins.grounding.mdetr.grounder import MdetrGrounder

    with tempfile.TemporaryDirectory() as d:
        subprocess.run([sys.executable, "-m", "cell.core.cli.main", "scene", "--seed", str(args.seed), "--out", d],
                       check=True, capture_output=True)
        rec = json.loads((Path(d) / "scene.json").read_text())
        rgb = cv2.cvtColor(cv2.imread(str(Path(d) / "rgb.png")), cv2.COLOR_BGR2RGB)
    K = np.asarray(rec["K"])
    obs = Observation(rgb=rgb, camera=Camera(CameraIntrinsics.from_K(K, rgb.shape[1], rgb.shape[0]), np.eye(4)))
    g = MdetrGrounder(MdetrConfig(weights=args.weights, num_threads=args.threads))
    g.setup()
    text = rec["instruction"]
    for i in range(3):
        try:
            g.ground(obs, f"{text} ({i})")
        except GroundingError:
            pass
    times = []
    for i in range(args.runs):
        t0 = time.perf_counter()
        try:
            g.ground(obs, text if i == 0 else f"{text}{' ' * (i % 7)}{'.' * (1 + i // 7)}")
        except GroundingError:
            pass
        times.append(1000 * (time.perf_counter() - t0))
    t = np.array(times)
    print(json.dumps({"runs": args.runs, "threads": torch.get_num_threads(), "image": [rgb.shape[1], rgb.shape[0]],
                      "median_ms": round(float(np.median(t)), 1), "p90_ms": round(float(np.percentile(t, 90)), 1),
                      "min_ms": round(float(t.min()), 1), "target_ms": 115}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

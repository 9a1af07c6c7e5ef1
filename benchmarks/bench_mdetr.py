"""Latency of the mdetr grounder: one 640×480 image + one instruction → target and base boxes
(resize, text encoding, network, joint role decision), median over N runs on this CPU, side by
side: RGB only (the paper's input) and RGB-D (plus the depth type checks and box refinement that
run in `cell run`), interleaved run by run.

    python benchmarks/bench_mdetr.py [--runs 50] [--threads 2] [--weights FILE]

The image is a datagen render (rgb, depth, K, instruction). The text encoder caches features of
repeated texts; the caches are emptied before every run, so the language model reads both the
instruction (for the instruction reader) and its reading (for the network), as for a fresh
command.
"""

from __future__ import annotations

import argparse
import json
import time
import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--weights", default="")
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()

    import torch

    from cell.core.data import Camera, CameraIntrinsics, Observation
    from cell.core.errors import GroundingError, InstructionError
    from cell.core.text.encoder import _CACHES
    from cell.plugins.grounding.mdetr.config import MdetrConfig
    from cell.plugins.grounding.mdetr.grounder import MdetrGrounder

    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator
    from cell.core.logs import configure_logging

    configure_logging(level="warning")
    gen = ImageGenerator(DatagenConfig())
    try:
        s = gen.generate(args.seed, 0)
    finally:
        gen.close()
    rgb, depth = s.rgb, s.depth
    cam = Camera(CameraIntrinsics.from_K(s.K, rgb.shape[1], rgb.shape[0]), s.T_world_cam)
    rgbd = Observation(rgb=rgb, camera=cam, depth=depth)
    observations = {"rgb": Observation(rgb=rgb, camera=cam), "rgbd": rgbd}
    g = MdetrGrounder(MdetrConfig(weights=args.weights, num_threads=args.threads))
    g.setup()
    text = s.task.instruction
    for i in range(3):
        for mode, obs in observations.items():
            try:
                g.ground(obs, text)
            except (GroundingError, InstructionError):
                pass
    times: dict[str, list[float]] = {k: [] for k in observations}
    for i in range(args.runs):
        for mode, obs in observations.items():
            for cache in _CACHES.values():
                cache.clear()
            t0 = time.perf_counter()
            try:
                g.ground(obs, text)
            except (GroundingError, InstructionError):
                pass
            times[mode].append(1000 * (time.perf_counter() - t0))
    out = {"runs": args.runs, "threads": torch.get_num_threads(), "image": [rgb.shape[1], rgb.shape[0]],
           "instruction": text, "target_ms": 115}
    for mode, ts in times.items():
        t = np.array(ts)
        out[mode] = {"median_ms": round(float(np.median(t)), 1), "p90_ms": round(float(np.percentile(t, 90)), 1),
                     "min_ms": round(float(t.min()), 1)}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

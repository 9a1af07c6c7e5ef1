"""Benchmark of ``cell datagen``: images/s with 1 and 2 workers, bytes per image, and where
one image's time goes (single process).

    python benchmarks/bench_datagen.py [--images 60] [--shard-size 15]

Prints one JSON object. Run on an otherwise idle machine (other processes halve the figures).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path


def _dir_bytes(d: Path, exclude: str = "models") -> int:
    return sum(f.stat().st_size for f in d.rglob("*") if f.is_file() and exclude not in f.parts)


def _profile(n: int) -> dict[str, float]:
    """Mean seconds per image of each step, one process."""
    import numpy as np
    import pybullet as p

    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator, write_sample
    gen = ImageGenerator(DatagenConfig())
    acc = {"render": 0.0, "reset_without_render": 0.0, "annotate_and_randomise": 0.0, "write_files": 0.0}
    orig = p.getCameraImage
    spent = [0.0]

    def timed(*a, **k):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        r = orig(*a, **k)
        spent[0] += time.perf_counter() - t
        return r

    p.getCameraImage = timed
    tmp = Path(tempfile.mkdtemp())
    for sub in ("rgb", "depth", "mask_visib"):
        (tmp / sub).mkdir()
    try:
        gen.generate(0, 10_000)  # warm-up
        for i in range(n):
            spent[0] = 0.0
            t0 = time.perf_counter()
            st = gen.world.reset  # time reset separately from post-processing
            t_reset = [0.0]

            def reset(*a, **k):  # type: ignore[no-untyped-def]
                t = time.perf_counter()
                r = st(*a, **k)
                t_reset[0] += time.perf_counter() - t
                return r

            gen.world.reset = reset
            s = gen.generate(0, i)
            t1 = time.perf_counter()
            write_sample(tmp, i, s, gen.cfg)
            t2 = time.perf_counter()
            del gen.world.reset
            acc["render"] += spent[0]
            acc["reset_without_render"] += t_reset[0] - spent[0]
            acc["annotate_and_randomise"] += (t1 - t0) - t_reset[0]
            acc["write_files"] += t2 - t1
    finally:
        p.getCameraImage = orig
        gen.close()
        shutil.rmtree(tmp, ignore_errors=True)
    _ = np
    return {k: round(v / n * 1000, 1) for k, v in acc.items()}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--images", type=int, default=60)
    ap.add_argument("--shard-size", type=int, default=15)
    ap.add_argument("--profile-images", type=int, default=20)
    args = ap.parse_args()
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import generate_dataset
    cfg = DatagenConfig(shard_size=args.shard_size)
    res: dict[str, object] = {"images": args.images, "cpu_count": os.cpu_count(),
                              "resolution": f"{cfg.width}x{cfg.height}"}
    root = Path(tempfile.mkdtemp(prefix="bench_datagen_"))
    try:
        for w in (1, 2):
            out = root / f"w{w}"
            rep = generate_dataset(out, images=args.images, split="train", seed=123, workers=w, config=cfg,
                                   progress=False)
            res[f"images_per_s_{w}_worker{'s' if w > 1 else ''}"] = round(rep.images_per_s, 2)
            if w == 1:
                res["bytes_per_image"] = int(_dir_bytes(out) / args.images)
                res["bytes_per_image_by_kind"] = {
                    k: int(sum(f.stat().st_size for f in out.rglob(f"{k}/*") if f.is_file()) / args.images)
                    for k in ("rgb", "depth", "mask_visib")}
        same = (root / "w1" / "grounding_train.json").read_bytes() == (root / "w2" / "grounding_train.json").read_bytes()
        res["identical_annotations_1_vs_2_workers"] = same
        res["ms_per_image_single_process"] = _profile(args.profile_images)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    sys.stdout.write(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

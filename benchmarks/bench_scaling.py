"""Scaling checks: Ray datagen is identical to local multiprocessing, and a
2-process DDP training run follows the 1-process one.

    python benchmarks/bench_scaling.py [--images 200] [--seed 7] [--workers 2] [--ddp]

(a) renders the same dataset (``--images``, ``--seed``) with local multiprocessing
(``--workers`` processes) and through a local Ray (``executor="ray"``, ``--workers`` CPUs), then
compares every annotation file (all JSON but ``dataset.json``, which records the run) and every
image / depth / mask file byte for byte; prints ``identical`` and the images/s of each executor
(Ray's figure includes starting the local Ray, a few seconds).
(b) with ``--ddp``: trains LanPose and MDETR briefly on a small generated dataset through the
real CLI, once with one process and once with ``--devices 2`` (gloo on CPUs, or one GPU per
process), same seed and global batch, and prints the logged training losses of both.

Prints one JSON object. Other processes on the machine slow every figure down.
"""

from __future__ import annotations

import argparse
import csv
import filecmp
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _compare(a: Path, b: Path) -> dict[str, object]:
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.name != "dataset.json")
    fb = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file() and p.name != "dataset.json")
    ann = [p for p in fa if p.suffix == ".json"]
    diff_ann = [str(p) for p in ann if p not in fb or not filecmp.cmp(a / p, b / p, shallow=False)]
    diff_all = [str(p) for p in fa if p not in fb or not filecmp.cmp(a / p, b / p, shallow=False)]
    return {"annotation_files": len(ann), "files": len(fa), "same_file_list": fa == fb,
            "identical": fa == fb and not diff_ann, "all_files_identical": fa == fb and not diff_all,
            "differing": diff_all[:10]}


def datagen_identity(images: int, seed: int, workers: int, shard_size: int, tmp: Path) -> dict[str, object]:
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import generate_dataset

    cfg = DatagenConfig(shard_size=shard_size)
    res: dict[str, object] = {"images": images, "seed": seed, "workers": workers, "shard_size": shard_size,
                              "cpu_count": os.cpu_count(), "load_avg_before": os.getloadavg()}
    for ex in ("local", "ray"):
        t0 = time.perf_counter()
        generate_dataset(tmp / ex, images=images, split="train", seed=seed, workers=workers, config=cfg,
                         progress=False, executor=ex)
        dt = time.perf_counter() - t0
        res[f"{ex}_seconds"] = round(dt, 1)
        res[f"{ex}_img_per_s"] = round(images / dt, 2)
        res[f"{ex}_img_per_s_per_worker"] = round(images / dt / workers, 2)
    res["load_avg_after"] = os.getloadavg()
    res.update(_compare(tmp / "local", tmp / "ray"))
    return res


def _losses(path: Path, kind: str) -> list[float]:
    rows = list(csv.DictReader(path.open()))
    if kind == "pose":
        return [float(r["train_loss"]) for r in rows]
    return [float(r["loss"]) for r in rows if r["kind"] == "train"]


def ddp_compare(tmp: Path, seed: int) -> dict[str, object]:
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import generate_dataset

    data = tmp / "ddp_data"
    generate_dataset(data, images=16, split="train", seed=seed, workers=2, config=DatagenConfig(shard_size=8),
                     progress=False)
    cell = [sys.executable, "-m", "cell.core.cli.main"]
    out: dict[str, object] = {}
    for devices in (1, 2):
        d = tmp / f"run{devices}"
        d.mkdir()
        pose = cell + ["train", "pose", "--data", str(data), "--out", str(d / "pose.safetensors"),
                       "--stage1-steps", "60", "--stage2-steps", "20", "--batch", "16", "--val-every", "20",
                       "--val-images", "2", "--variants", "2", "--seed", "0", "--no-progress",
                       "--devices", str(devices)]
        ground = cell + ["train", "grounding", "--data", str(data), "--out", str(d / "mdetr.safetensors"),
                         "--epochs", "60", "--max-minutes", "0", "--batch-size", "8", "--image-size", "128x96",
                         "--val-every", "60", "--val-images", "4", "--warmup", "10", "--seed", "0",
                         "--devices", str(devices)]
        for kind, cmd, csv_name in (("pose", pose, "pose.csv"), ("grounding", ground, "mdetr.curves.csv")):
            t0 = time.perf_counter()
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode:
                raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stderr[-3000:]}")
            out[f"{kind}_{devices}proc_seconds"] = round(time.perf_counter() - t0, 1)
            out[f"{kind}_{devices}proc_losses"] = _losses(d / csv_name, kind)
    for kind in ("pose", "grounding"):
        a, b = out[f"{kind}_1proc_losses"], out[f"{kind}_2proc_losses"]
        out[f"{kind}_max_rel_diff"] = round(max(abs(x - y) / abs(x) for x, y in zip(a, b)), 4)  # type: ignore[arg-type]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=200)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--shard-size", type=int, default=50)
    ap.add_argument("--ddp", action="store_true", help="also run the 1- vs 2-process training comparison")
    ap.add_argument("--skip-datagen", action="store_true")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_scaling_"))
    res: dict[str, object] = {}
    try:
        if not args.skip_datagen:
            res["datagen"] = datagen_identity(args.images, args.seed, args.workers, args.shard_size, tmp)
        if args.ddp:
            res["ddp"] = ddp_compare(tmp, args.seed)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

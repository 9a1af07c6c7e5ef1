"""Training with DistributedDataParallel: real 2-process gloo runs on CPU (torchrun) of both
trainers on tiny generated datasets against 1-process runs with the same seed and global batch.

Tolerances. Both trainers are exact in expectation: every rank draws the same global batch and
trains on its half, DDP averages the gradients, and MDETR's batch norm is synchronised over the
global batch (``ddp.sync_batchnorm``). What remains is float32 summation order (the first logged
MDETR step agrees to ~3e-5 relative, measured), LanPose's XYZ / region losses being normalised
by each half's mask pixels instead of the whole batch's, and chaos: small differences grow
through MDETR's Hungarian matching step by step. So (1) the first logged value must agree
tightly, and (2) the later curve only "within noise", with noise measured in the test itself:
the 2-process curve must stay closer to the 1-process curve than a 1-process run with another
seed does, and within a few percent of it.

This file is also the worker that torchrun starts (``python tests/test_ddp.py worker …``).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve()
ENV = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1")


def _worker(kind: str, data: str, out: str, seed: int) -> None:
    import torch

    from cell.core.distributed import ddp

    proc = ddp.init_process(prefer_cuda=False) if ddp.under_torchrun() else None
    if kind == "pose":
        from cell.plugins.pose.lanpose.config import ModelConfig, TrainConfig
        from cell.plugins.pose.lanpose.train import train
        tcfg = TrainConfig(stage1_steps=40, stage2_steps=10, batch=8, lr=2e-3, warmup=5, val_every=5, val_images=2,
                           variants=2, threads=1, seed=seed)
        train(Path(data), Path(out), mcfg=ModelConfig(width=16, pnp_dim=32, lang_dim=32), tcfg=tcfg,
              cache_dir=Path(out).parent / "cache", progress=False, dist=proc, stages=(1, 2))
    else:
        from cell.plugins.grounding.mdetr.config import MdetrModelConfig, TrainConfig
        from cell.plugins.grounding.mdetr.train import train
        m = MdetrModelConfig(image_size=(64, 48), backbone_channels=(8, 16, 16, 32), hidden_dim=32, nheads=2,
                             enc_layers=1, dec_layers=2, dim_feedforward=64, num_queries=6)
        # p_negative 0: absent-referent captions change a half's box count, hence its loss normalisation
        cfg = TrainConfig(data=data, out=out, val_data=data, epochs=20, max_minutes=0, batch_size=8, lr=1e-3,
                          seed=seed, threads=1, val_every=20, val_images=4, log_every=1, warmup_steps=5,
                          p_negative=0.0, model=m)
        train(cfg, dist=proc)
    print("RESULT " + json.dumps({"rank": proc.rank if proc else 0, "world": proc.world_size if proc else 1,
                                  "threads": torch.get_num_threads()}), flush=True)
    if proc is not None:
        ddp.finish(proc)


def _start(kind: str, data: Path, out: Path, seed: int = 0, nproc: int = 1) -> subprocess.Popen:
    out.parent.mkdir(parents=True, exist_ok=True)
    launch = [sys.executable] if nproc == 1 else [sys.executable, "-m", "torch.distributed.run", "--standalone",
                                                   f"--nproc-per-node={nproc}"]
    return subprocess.Popen(launch + [str(HERE), "worker", kind, str(data), str(out), str(seed)], env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait(p: subprocess.Popen, timeout: float = 600) -> list[dict]:
    so, se = p.communicate(timeout=timeout)
    assert p.returncode == 0, se[-4000:]
    # the ranks share stdout: another rank's log line can follow a RESULT object on its line
    dec = json.JSONDecoder()
    return [dec.raw_decode(line.split("RESULT ", 1)[1])[0] for line in so.splitlines() if "RESULT " in line]


def _pose_curve(out: Path) -> list[float]:
    return [float(r["train_loss"]) for r in csv.DictReader(out.with_suffix(".csv").open())]


def _mdetr_curve(out: Path) -> np.ndarray:
    rows = [r for r in csv.DictReader(out.with_name(out.stem + ".curves.csv").open()) if r["kind"] == "train"]
    return np.array([float(r["loss"]) for r in rows])


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Both trainers, 1 process (seeds 0 and 1) and 2 processes (seed 0); the 1-process runs go
    two at a time (the machine has 2 cores)."""
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import generate_dataset
    from cell.plugins.grounding.mdetr.toydata import write_toy_dataset

    root = tmp_path_factory.mktemp("ddp")
    generate_dataset(root / "pose_data", images=8, split="train", seed=11, config=DatagenConfig(shard_size=4),
                     progress=False)
    write_toy_dataset(root / "toy", n=16, seed=0, size=(64, 48))
    r = {"pose_data": root / "pose_data", "toy": root / "toy"}
    for kind, data in (("pose", root / "pose_data"), ("mdetr", root / "toy")):
        ext = ".safetensors"
        a = _start(kind, data, root / f"{kind}1" / f"w{ext}", 0)
        b = _start(kind, data, root / f"{kind}1s" / f"w{ext}", 1)
        _wait(a), _wait(b)
        res = _wait(_start(kind, data, root / f"{kind}2" / f"w{ext}", 0, nproc=2))
        r[f"{kind}_ranks"] = res  # type: ignore[assignment]
        for tag in ("1", "1s", "2"):
            r[f"{kind}{tag}"] = root / f"{kind}{tag}" / f"w{ext}"
    return r


def _ranks_agree(res: list[dict]) -> None:
    assert sorted((x["rank"], x["world"]) for x in res) == [(0, 2), (1, 2)]  # both ranks finished


def test_lanpose_two_processes_match_one(runs) -> None:
    out = runs["pose2"]
    _ranks_agree(runs["pose_ranks"])
    # rank 0 wrote everything: weights, curves (csv + png), resumable checkpoint
    ck = Path(str(out) + ".ckpt")
    assert out.exists() and out.with_suffix(".csv").exists() and out.with_suffix(".png").exists()
    assert (ck / "model.safetensors").exists() and (ck / "opt.safetensors").exists() and (ck / "state.json").exists()
    one, two, other = (np.array(_pose_curve(runs[k])) for k in ("pose1", "pose2", "pose1s"))
    assert len(one) == len(two) == 10  # 8 stage-1 windows of 5 steps + 2 of stage 2
    rel = np.abs(two - one) / one
    assert rel[0] < 0.01, (one, two)  # the first 5 steps: same batches, same init
    assert rel.max() < 0.05, (one, two)
    assert np.abs(two - one).mean() < np.abs(other - one).mean(), (one, two, other)


def test_mdetr_two_processes_match_one(runs) -> None:
    out = runs["mdetr2"]
    _ranks_agree(runs["mdetr_ranks"])
    for f in (out, out.with_name("w.curves.csv"), out.with_name("w.curves.png"), out.with_name("w.metrics.json"),
              out.with_name("w.state.safetensors"), out.parent / "MODEL_CARD.md"):
        assert f.exists(), f
    one, two, other = (_mdetr_curve(runs[k]) for k in ("mdetr1", "mdetr2", "mdetr1s"))
    assert len(one) == len(two) == 40
    assert abs(two[0] - one[0]) / one[0] < 1e-3, (one[0], two[0])  # step 1: same weights, same global batch
    w1, w2, wo = (x.reshape(8, 5).mean(1) for x in (one, two, other))  # 5-step windows
    assert (np.abs(w2 - w1) / w1).max() < 0.06, (w1, w2)
    assert np.abs(w2 - w1).mean() < np.abs(wo - w1).mean(), (w1, w2, wo)
    assert two[-5:].mean() < 0.8 * two[:5].mean()  # and it learns


def test_cli_devices_relaunches_under_torchrun(runs, tmp_path) -> None:
    """``cell train grounding --devices 2`` re-launches itself under torchrun; rank 0 writes
    the weights, curves, metrics and model card, and prints the summary once."""
    out = tmp_path / "cli.safetensors"
    cmd = [sys.executable, "-m", "cell.core.cli.main", "train", "grounding", "--data", str(runs["toy"]),
           "--val-data", str(runs["toy"]), "--out", str(out), "--epochs", "3", "--max-minutes", "0",
           "--batch-size", "8", "--image-size", "64x48", "--queries", "6", "--val-every", "6", "--val-images", "4",
           "--warmup", "2", "--devices", "2"]
    r = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-4000:]
    summaries = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    assert len(summaries) == 1 and summaries[0]["steps"] == 6, r.stdout
    assert out.exists() and (tmp_path / "MODEL_CARD.md").exists() and (tmp_path / "cli.metrics.json").exists()
    bad = subprocess.run(cmd[:-1] + ["3"], env=ENV, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "divisible" in bad.stderr


if __name__ == "__main__" and len(sys.argv) > 1 and sys.argv[1] == "worker":
    _worker(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]))

"""Datagen through a local Ray (2 CPUs) gives byte-identical annotations to local
multiprocessing, even when a worker process is killed mid-run (the task is retried)."""

import filecmp
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig  # noqa: E402
from cell.plugins.hardware.pybullet.datagen.generator import generate_dataset  # noqa: E402
from cell.core.distributed.ray_exec import KILL_ONCE_ENV  # noqa: E402


def _files(root: Path) -> list[Path]:
    return sorted(p.relative_to(root) for p in root.rglob("*.json") if p.name != "dataset.json")


def test_ray_datagen_matches_local_and_survives_a_killed_worker(tmp_path, monkeypatch):
    cfg = DatagenConfig(shard_size=2, width=160, height=120)
    local = generate_dataset(tmp_path / "local", images=6, split="train", seed=5, workers=2, config=cfg,
                             progress=False)
    marker = tmp_path / "killed"
    monkeypatch.setenv(KILL_ONCE_ENV, str(marker))
    remote = generate_dataset(tmp_path / "ray", images=6, split="train", seed=5, workers=2, config=cfg,
                              progress=False, executor="ray")
    assert marker.exists(), "the fault injection did not kill a worker"
    assert local.counts == remote.counts and remote.rendered == 6
    a, b = _files(tmp_path / "local"), _files(tmp_path / "ray")
    assert a == b and len(a) > 5
    for rel in a:
        assert filecmp.cmp(tmp_path / "local" / rel, tmp_path / "ray" / rel, shallow=False), rel
    assert not list((tmp_path / "ray" / "train").glob(".tmp-*")), "a dead worker's temp shard was left behind"
    scenes = sorted(p.name for p in (tmp_path / "ray" / "train").iterdir())
    assert len(scenes) == 3  # nothing lost, nothing duplicated

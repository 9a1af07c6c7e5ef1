"""``cell eval episodes --executor ray``: a few episodes through a local Ray (2 CPUs) give the
same rows and summary as the local run, even when a worker is killed mid-run (retried)."""

from __future__ import annotations

from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from cell.core.cli.eval_cmd import run_episodes, run_episodes_ray, summarize  # noqa: E402
from cell.core.distributed.ray_exec import KILL_ONCE_ENV  # noqa: E402

PLUGINS = "oracle-grounding,oracle-pose,pybullet"
SAME = ("seed", "instruction", "target_type", "base_type", "action", "success", "failure_stage", "error")


def test_ray_episodes_match_local_with_a_killed_worker(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    local = run_episodes(PLUGINS, 2, 3, progress=False)
    marker = tmp_path / "killed"
    monkeypatch.setenv(KILL_ONCE_ENV, str(marker))
    remote = run_episodes_ray(PLUGINS, 2, 3, progress=False, jsonl=tmp_path / "e.jsonl", workers=2)
    assert marker.exists(), "the fault injection did not kill a worker"
    assert [r["seed"] for r in remote] == [3, 4]         # in order, nothing lost or duplicated
    assert len((tmp_path / "e.jsonl").read_text().splitlines()) == 2
    for a, b in zip(local, remote):
        assert {k: a[k] for k in SAME} == {k: b[k] for k in SAME}
        assert b["assembly_error_mm"] == pytest.approx(a["assembly_error_mm"], abs=1e-6)
    assert summarize(local) == summarize(remote)

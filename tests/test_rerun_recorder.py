"""The ``rerun`` recorder plugin: `cell eval episodes … --set rerun.dir=DIR` writes one ``.rrd``
per episode from the lifecycle hooks, read back here with Rerun's own file reader: the robot
model and its planned joint motion, the camera with image, depth and grounded boxes, the
estimated poses, the grasp, gripper commands, the step events and the result."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

rr = pytest.importorskip("rerun")


def _read(path: Path) -> tuple[Counter, dict[str, list[str]]]:
    """(rows per entity path, the texts logged per entity path) of a recording."""
    from rerun.chunk import RrdReader

    rows: Counter = Counter()
    texts: dict[str, list[str]] = {}
    for chunk in RrdReader(path).stream():
        entity = str(chunk.entity_path)
        batch = chunk.to_record_batch()
        rows[entity] += batch.num_rows
        for name in batch.schema.names:
            if name.endswith(":text"):
                texts.setdefault(entity, []).extend(v[0] for v in batch.column(name).to_pylist() if v)
    return rows, texts


def test_eval_episodes_write_one_recording_each(tmp_path) -> None:
    out = tmp_path / "rrd"
    r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "--plugins",
                        "oracle-grounding,oracle-pose,pybullet,rerun", "eval", "episodes", "--episodes", "2",
                        "--seed", "3", "--out", str(tmp_path / "eval"), "--no-progress", "--set", f"rerun.dir='{out}'"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode in (0, 1), r.stderr[-3000:]
    files = sorted(out.glob("*.rrd"))
    assert [f.name for f in files] == ["episode_000003.rrd", "episode_000004.rrd"]
    rows, texts = _read(files[0])
    for entity in ("/world/camera", "/world/camera/image", "/world/camera/image/depth", "/world/camera/image/boxes",
                   "/world/camera/target", "/world/camera/base", "/world/camera/assembly", "/world/grasp",
                   "/world/place", "/gripper/width", "/episode/instruction", "/episode/result"):
        assert rows[entity] >= 1, (entity, sorted(rows))
    assert any(e.startswith("/world/robot/") and "visual" in e for e in rows)  # the robot's geometry
    for j in range(1, 8):  # the planned motion of every arm joint, on the plan timeline
        assert rows[f"/world/robot/joints/iiwa_joint_{j}"] >= 20 and rows[f"/joints/iiwa_joint_{j}"] >= 20
    events = texts["/episode/events"]
    for step in ("capture", "grounding", "pose", "grasp", "motion", "execute"):
        assert any(e.startswith(f"{step} done") for e in events), events
    assert texts["/episode/result"][0].startswith(("SUCCESS", "FAILED"))


def test_a_failed_step_and_result_are_recorded(tmp_path) -> None:
    from cell.core.data import EpisodeResult, StageRecord
    from cell.core.errors import NothingGrounded
    from cell.plugins.record.rerun.recorder import EpisodeRecording

    path = tmp_path / "ep.rrd"
    rec = EpisodeRecording(path, instruction="put the purple peg on the cube", seed=7, robot=False)
    rec.on_step_error("grounding", "mdetr", NothingGrounded("no purple block in view"))
    rec.on_episode_end(EpisodeResult(success=False, instruction="put the purple peg on the cube", plugins={},
                                     stages=(StageRecord("grounding", "mdetr", 0.1, False),), failure_stage="grounding",
                                     error="no purple block in view"))
    rows, texts = _read(path)
    assert not any(e.startswith("/world/robot") for e in rows)  # robot=False: no model
    assert any("grounding FAILED (mdetr): NothingGrounded: no purple block in view" in e for e in texts["/episode/events"])
    assert texts["/episode/result"] == ["FAILED at grounding: no purple block in view"]
    assert texts["/episode/instruction"] == ["put the purple peg on the cube"]


def test_where_the_recordings_go(tmp_path) -> None:
    from cell.plugins.record.rerun.plugin import RerunRecorder

    rec = RerunRecorder()
    assert rec.path_for(3, None) is None
    assert rec.path_for(3, str(tmp_path)) == tmp_path / "episode.rrd"
    rec.config.dir = str(tmp_path / "all")
    assert rec.path_for(12, str(tmp_path)) == tmp_path / "all" / "episode_000012.rrd"

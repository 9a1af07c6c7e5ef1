"""The ``lerobot`` recorder plugin: episodes of the simulated cell appended to one LeRobot v3.0
dataset, read back here by its documented layout with a reader of the test's own (pyarrow for
the parquet files, PyAV for the video), not with the plugin's code: ``meta/info.json``,
``meta/tasks.parquet``, ``meta/episodes``, ``data``, ``videos`` and ``meta/stats.json`` agree
with each other and with what the episodes did."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
av = pytest.importorskip("av")

PLUGINS = "oracle-grounding,oracle-pose,pybullet,lerobot"
WRIST = "observation.images.wrist"
FPS = 10


def _cell(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cell.core.cli.main", "--plugins", PLUGINS, *args],
                          capture_output=True, text=True, timeout=300, cwd=cwd)


def _parquets(folder: Path) -> list[Path]:
    return sorted(folder.glob("chunk-*/file-*.parquet"))


def read_dataset(root: Path) -> dict[str, Any]:
    """Read and check a LeRobot v3.0 dataset by its layout; returns what it holds: ``info``,
    ``tasks`` (index → text), ``episodes`` (rows), ``frames`` (columns as arrays) and
    ``video_frames`` (per episode, the decoded RGB frames). Raises AssertionError where the
    files disagree."""
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    fps = info["fps"]
    assert isinstance(fps, int) and fps > 0
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    feats = info["features"]
    for key, dtype in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                       ("index", "int64"), ("task_index", "int64")):
        assert feats[key]["dtype"] == dtype and feats[key]["shape"] == [1], key
    for key in ("observation.state", "action"):
        assert feats[key]["dtype"] == "float32" and feats[key]["shape"] == [8], key
        assert feats[key]["names"] == [f"iiwa_joint_{i}" for i in range(1, 8)] + ["gripper_opening"]
    video = feats[WRIST]
    assert video["dtype"] == "video" and video["names"] == ["height", "width", "channels"]
    H, W, C = video["shape"]
    assert C == 3 and video["info"]["video.codec"] == "h264" and video["info"]["video.fps"] == fps
    assert (video["info"]["video.height"], video["info"]["video.width"]) == (H, W)

    t = pq.read_table(root / "meta" / "tasks.parquet").to_pydict()
    tasks = dict(zip(t["task_index"], t["task"]))
    assert sorted(tasks) == list(range(len(tasks))) == list(range(info["total_tasks"]))

    episodes = [r for p in _parquets(root / "meta" / "episodes") for r in pq.read_table(p).to_pylist()]
    episodes.sort(key=lambda r: r["episode_index"])
    assert [e["episode_index"] for e in episodes] == list(range(info["total_episodes"]))
    assert info["splits"] == {"train": f"0:{info['total_episodes']}"}

    tables = [pq.read_table(root / info["data_path"].format(chunk_index=c, file_index=f))
              for c, f in sorted({(e["data/chunk_index"], e["data/file_index"]) for e in episodes})]
    table = pa.concat_tables(tables)
    for key in ("observation.state", "action"):  # as LeRobot declares a float32 vector of 8
        typ = table.schema.field(key).type
        assert pa.types.is_fixed_size_list(typ) and typ.list_size == 8 and typ.value_type == pa.float32(), typ
    assert table.schema.field("timestamp").type == pa.float32()
    frames = {k: np.asarray(v) for k, v in table.to_pydict().items()}
    n_rows = len(frames["index"])
    assert n_rows == info["total_frames"] == sum(e["length"] for e in episodes)
    assert np.array_equal(frames["index"], np.arange(n_rows))
    for key in ("observation.state", "action"):
        frames[key] = frames[key].astype(np.float32)
        assert frames[key].shape == (n_rows, 8)

    video_frames: dict[int, np.ndarray] = {}
    decoded: dict[tuple[int, int], list[tuple[float, np.ndarray]]] = {}
    end = 0
    for e in episodes:
        ep, n = e["episode_index"], e["length"]
        assert (e["dataset_from_index"], e["dataset_to_index"]) == (end, end + n)
        end += n
        rows = np.flatnonzero(frames["episode_index"] == ep)
        assert len(rows) == n and np.array_equal(rows, np.arange(e["dataset_from_index"], e["dataset_to_index"]))
        assert np.array_equal(frames["frame_index"][rows], np.arange(n))
        assert np.allclose(frames["timestamp"][rows], np.arange(n) / fps, atol=1e-6)  # k / fps
        assert set(frames["task_index"][rows].tolist()) == {next(k for k, v in tasks.items() if v == e["tasks"][0])}
        # the episode's frames in its video file: those presented in [from_timestamp, to_timestamp)
        slot = (e[f"videos/{WRIST}/chunk_index"], e[f"videos/{WRIST}/file_index"])
        if slot not in decoded:
            path = root / info["video_path"].format(video_key=WRIST, chunk_index=slot[0], file_index=slot[1])
            with av.open(str(path)) as src:
                decoded[slot] = [(float(f.pts * f.time_base), f.to_ndarray(format="rgb24")) for f in src.decode(video=0)]
        t0, t1 = e[f"videos/{WRIST}/from_timestamp"], e[f"videos/{WRIST}/to_timestamp"]
        assert abs((t1 - t0) * fps - n) < 1e-6
        mine = [(ts, img) for ts, img in decoded[slot] if t0 - 1e-4 <= ts < t1 - 1e-4]
        assert len(mine) == n, (ep, len(mine), n)
        assert np.allclose([ts - t0 for ts, _ in mine], np.arange(n) / fps, atol=1e-4)
        video_frames[ep] = np.stack([img for _, img in mine])
        assert video_frames[ep].shape == (n, H, W, 3)
    assert sum(len(v) for v in decoded.values()) == n_rows  # no frame outside an episode

    stats = json.loads((root / "meta" / "stats.json").read_text())
    for key in ("observation.state", "action"):
        s = {k: np.asarray(v) for k, v in stats[key].items()}
        assert s["count"].tolist() == [n_rows]
        assert np.allclose(s["min"], frames[key].min(0), atol=1e-6) and np.allclose(s["max"], frames[key].max(0), atol=1e-6)
        assert np.allclose(s["mean"], frames[key].astype(np.float64).mean(0), atol=1e-5)
    assert np.asarray(stats[WRIST]["mean"]).shape == (3, 1, 1)
    return {"info": info, "tasks": tasks, "episodes": episodes, "frames": frames, "video_frames": video_frames}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One dataset written by two processes: ``cell eval episodes`` (an episode of seed 3), then
    ``cell run`` (seed 4) whose success threshold no placement meets, a failed episode."""
    tmp = tmp_path_factory.mktemp("lerobot")
    ds = tmp / "dataset"
    r = _cell("eval", "episodes", "--episodes", "1", "--seed", "3", "--out", str(tmp / "eval"), "--no-progress",
              "--set", f"lerobot.dir='{ds}'", cwd=tmp)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = [json.loads(line) for line in (tmp / "eval" / "episodes.jsonl").read_text().splitlines()]
    r = _cell("run", "--seed", "4", "--json", "--out", str(tmp / "run"), "--set", f"lerobot.dir='{ds}'",
              "--set", "pybullet.success_threshold_mm=0.001", cwd=tmp)
    assert r.returncode == 1, r.stderr[-3000:]
    return {"root": ds, "results": [rows[0], json.loads(r.stdout)]}


def test_the_dataset_holds_every_episode(recorded: dict[str, Any]) -> None:
    ds = read_dataset(recorded["root"])
    info, episodes = ds["info"], ds["episodes"]
    assert info["fps"] == FPS and info["total_episodes"] == 2 and info["robot_type"] == "kuka_iiwa14"
    assert info["features"][WRIST]["shape"] == [120, 160, 3]  # the 640×480 camera at image_scale 0.25
    for e, res in zip(episodes, recorded["results"]):
        assert e["tasks"] == [res["instruction"]] and res["instruction"].strip()  # the task is the instruction
        assert ds["tasks"][int(ds["frames"]["task_index"][e["dataset_from_index"]])] == res["instruction"]
        assert e["seed"] == res["seed"] and e["success"] is res["success"]
        assert e["failure_stage"] == res["failure_stage"]
        assert e["length"] >= 20  # at least 2 s of motion: grasp, carry, place
    assert episodes[1]["success"] is False and episodes[1]["assembly_error_mm"] is not None  # a failed episode is data


def test_state_and_action_follow_the_executed_motion(recorded: dict[str, Any]) -> None:
    from cell.core.robot.gripper import STROKE
    from cell.core.robot.limits import iiwa14_limits

    ds = read_dataset(recorded["root"])
    lim = iiwa14_limits()
    f = ds["frames"]
    for e in ds["episodes"]:
        rows = slice(e["dataset_from_index"], e["dataset_to_index"])
        state, action = f["observation.state"][rows].astype(np.float64), f["action"][rows].astype(np.float64)
        assert np.all(state[:, :7] >= lim.lower - 1e-6) and np.all(state[:, :7] <= lim.upper + 1e-6)
        assert np.all(action[:, :7] >= lim.lower - 1e-6) and np.all(action[:, :7] <= lim.upper + 1e-6)
        assert np.all((state[:, 7] >= -1e-4) & (state[:, 7] <= STROKE + 1e-4))
        assert np.all((action[:, 7] >= 0.0) & (action[:, 7] <= STROKE + 1e-6))
        assert np.ptp(state[:, :7], axis=0).max() > 0.2  # the arm moved (rad)
        assert np.ptp(state[:, 7]) > 0.01  # the gripper closed on the block and opened (m)
        # frame k's action is the command in force at frame k + 1, where the arm then is, ahead
        # of frame k's own state while the arm moves
        assert np.abs(action[:-1, :7] - state[1:, :7]).max() < 5e-3
        assert np.abs(action[:-1, :7] - state[:-1, :7]).max() > 0.02
        # the wrist camera moves with the arm: the picture changes between the first and the last frame
        v = ds["video_frames"][e["episode_index"]].astype(np.int16)
        assert np.abs(v[0] - v[-1]).mean() > 5


def test_a_broken_dataset_is_caught_by_the_reader(recorded: dict[str, Any], tmp_path: Path) -> None:
    """The reader's checks can fail: a data file with a row missing, and a video with a frame
    missing, are both refused."""
    for broken in ("data", "video"):
        copy = tmp_path / broken
        shutil.copytree(recorded["root"], copy)
        if broken == "data":
            path = copy / "data" / "chunk-000" / "file-000.parquet"
            table = pq.read_table(path)
            pq.write_table(table.slice(0, table.num_rows - 1), path)
        else:
            path = copy / "videos" / WRIST / "chunk-000" / "file-000.mp4"
            _drop_last_frame(path)
        with pytest.raises(AssertionError):
            read_dataset(copy)


def _drop_last_frame(path: Path) -> None:
    tmp = path.with_name("cut.mp4")
    with av.open(str(path)) as src, av.open(str(tmp), "w", format="mp4") as out:
        ist = src.streams.video[0]
        ost = out.add_stream_from_template(ist)
        packets = [p for p in src.demux(ist) if p.dts is not None]
        for p in packets[:-1]:
            p.stream = ost
            out.mux(p)
    tmp.replace(path)


def test_an_interrupted_append_is_dropped_by_the_next(tmp_path: Path) -> None:
    """Rows and frames an append left past the last episode row (a process stopped between two
    renames) are not part of the dataset after the next append."""
    from cell.plugins.record.lerobot.frames import EpisodeFrames
    from cell.plugins.record.lerobot.writer import DatasetWriter, EpisodeOutcome

    rng = np.random.default_rng(0)

    def episode(n: int) -> EpisodeFrames:
        f = EpisodeFrames(tuple(f"iiwa_joint_{i}" for i in range(1, 8)), fps=FPS, height=24, width=32)
        for _ in range(n):
            f.add(rng.uniform(-1, 1, 7), 0.05, rng.uniform(-1, 1, 7), 0.04, rng.integers(0, 256, (24, 32, 3), np.uint8))
        return f

    root = tmp_path / "ds"
    writer = DatasetWriter(root, fps=FPS)
    writer.append(episode(4), "insert the peg", EpisodeOutcome(success=True, seed=1))
    before = {p: p.read_bytes() for p in (root / "meta").rglob("*") if p.is_file()}
    writer.append(episode(3), "stack the cube", EpisodeOutcome(success=False, seed=2, failure_stage="grasp"))
    for path, content in before.items():  # the metadata as before the second append: its rows are orphans
        path.write_bytes(content)
    with pytest.raises(AssertionError):
        read_dataset(root)
    done = writer.append(episode(5), "insert the peg", EpisodeOutcome(success=True, seed=3))
    ds = read_dataset(root)
    assert done.episode_index == 1 and [e["length"] for e in ds["episodes"]] == [4, 5]
    assert [e["seed"] for e in ds["episodes"]] == [1, 3] and ds["tasks"] == {0: "insert the peg"}


def test_an_incompatible_folder_is_refused(tmp_path: Path, recorded: dict[str, Any]) -> None:
    from cell.core.errors import ConfigError
    from cell.plugins.record.lerobot.config import LeRobotConfig

    (tmp_path / "notes.txt").write_text("not a dataset")
    with pytest.raises(ConfigError, match="not a LeRobot dataset"):
        LeRobotConfig(dir=str(tmp_path))
    with pytest.raises(ConfigError, match="10 frames/s"):
        LeRobotConfig(dir=str(recorded["root"]), fps=30)
    with pytest.raises(ConfigError, match="image_scale"):
        LeRobotConfig(image_scale=0.0)
    LeRobotConfig(dir=str(recorded["root"]), fps=FPS)  # the same rate: appendable


def test_where_the_dataset_goes(tmp_path: Path) -> None:
    from cell.plugins.record.lerobot.plugin import LeRobotRecorder

    rec = LeRobotRecorder()
    assert rec.dataset_for(None) is None
    assert rec.dataset_for(str(tmp_path)) == tmp_path / "lerobot"
    rec.config.dir = str(tmp_path / "all")
    assert rec.dataset_for(str(tmp_path)) == tmp_path / "all"


def test_video_frame_times(tmp_path: Path) -> None:
    """Joined episode videos present frame j at j / fps, and a part can be cut after any frame."""
    from cell.plugins.record.lerobot.video import count_frames, encode_frames, join_videos

    a, b = tmp_path / "a.mp4", tmp_path / "b.mp4"
    encode_frames(np.full((5, 16, 16, 3), 40, np.uint8), a, fps=FPS)
    encode_frames(np.full((3, 16, 16, 3), 200, np.uint8), b, fps=FPS)
    out = tmp_path / "ab.mp4"
    assert join_videos([(a, 4), (b, None)], out, fps=FPS) == 7 == count_frames(out)
    with av.open(str(out)) as src:
        got = [(f.pts * f.time_base, int(f.to_ndarray(format="rgb24").mean())) for f in src.decode(video=0)]
    assert [t for t, _ in got] == [Fraction(j, FPS) for j in range(7)]
    assert [v > 120 for _, v in got] == [False] * 4 + [True] * 3

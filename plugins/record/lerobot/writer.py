"""Appending one episode to a LeRobot v3.0 dataset on disk (:mod:`.layout`), so that the dataset
is complete and loadable after every episode.

An append holds an exclusive lock on ``<dataset>/.lock`` (processes on one machine, such as
``cell eval episodes --workers N``, take turns) and reads the dataset's state from disk: the
episode rows of ``meta/episodes`` are the record of what the dataset holds. It then writes, each
file to ``<name>.tmp`` first and renamed over the old one, in this order:

1. ``meta/tasks.parquet``, when the instruction is a new task;
2. the video file: its recorded frames, then the episode's (packets copied, not re-encoded);
3. the data file: its recorded rows, then the episode's rows (one row group per episode);
4. the episode metadata file with the episode's row;
5. ``meta/stats.json`` (over all episodes) and ``meta/info.json`` (counts, splits).

A process stopped between two episodes leaves a complete dataset. One stopped inside an append
(a few milliseconds, between two renames) can leave frames or rows past the last episode row in
a video or data file; the next append drops them, as it keeps only what the episode rows
account for.
"""

from __future__ import annotations

import json
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import structlog

from cell.core.errors import ValidationError
from cell.plugins.record.lerobot import layout
from cell.plugins.record.lerobot.frames import EpisodeFrames
from cell.plugins.record.lerobot.layout import ACTION, STATE, WRIST, FileSlot, LeRobotFormatError
from cell.plugins.record.lerobot.stats import Stats, aggregate, image_stats, to_json, vector_stats
from cell.plugins.record.lerobot.tables import (data_table, episode_row, episodes_schema, stats_of_row,
                                                tasks_table)
from cell.plugins.record.lerobot.video import encode_frames, join_videos, stream_signature

log = structlog.get_logger(__name__)

MB = 1024.0 * 1024.0


@dataclass(frozen=True)
class EpisodeOutcome:
    """What the cell says of an episode: ``success``, its ``seed`` (None: not seeded), the
    failing step (``failure_stage``, None on success) and the measured errors (mm, degrees;
    None where not measured)."""

    success: bool
    seed: int | None = None
    failure_stage: str | None = None
    assembly_error_mm: float | None = None
    rotation_error_deg: float | None = None


@dataclass(frozen=True)
class AppendedEpisode:
    """Where an appended episode went: its ``episode_index``, ``length`` (frames), ``task_index``
    and the wall-clock ``seconds`` the append took (encoding included)."""

    episode_index: int
    length: int
    task_index: int
    seconds: float


@contextmanager
def _locked(root: Path) -> Iterator[None]:
    import fcntl

    with open(root / layout.LOCK_NAME, "a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _replace(tmp: Path, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    os.replace(tmp, path)


def _write_json(path: Path, doc: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=4))
    _replace(tmp, path)


def _slot(row: dict[str, Any], prefix: str) -> FileSlot:
    return FileSlot(int(row[f"{prefix}/chunk_index"]), int(row[f"{prefix}/file_index"]))


class DatasetWriter:
    """Appends episodes to the dataset at ``root`` (created on the first append) at ``fps``;
    wrist videos encoded with ``crf`` and ``keyframe_interval`` (:func:`.video.encode_frames`);
    ``robot_type`` goes into a new dataset's ``info.json``."""

    def __init__(self, root: str | Path, *, fps: int, robot_type: str = "kuka_iiwa14", crf: int = 23,
                 keyframe_interval: int = 2) -> None:
        self.root = Path(root)
        self.fps = int(fps)
        self.robot_type = robot_type
        self.crf = int(crf)
        self.keyframe_interval = int(keyframe_interval)

    # -- reading the state -------------------------------------------------------------------
    def _episode_rows(self) -> list[dict[str, Any]]:
        rows: list[dict[str, Any]] = []
        for path in sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
            rows += pq.read_table(path).to_pylist()
        rows.sort(key=lambda r: int(r["episode_index"]))
        if [int(r["episode_index"]) for r in rows] != list(range(len(rows))):
            raise LeRobotFormatError(f"the episode rows of {self.root} are not numbered 0 … {len(rows) - 1}")
        return rows

    def _tasks(self) -> list[str]:
        path = self.root / layout.TASKS_PATH
        if not path.is_file():
            return []
        t = pq.read_table(path)
        order = np.argsort(np.asarray(t.column("task_index").to_pylist()))
        return [str(t.column("task")[int(i)]) for i in order]

    # -- appending ---------------------------------------------------------------------------
    def append(self, frames: EpisodeFrames, task: str, outcome: EpisodeOutcome) -> AppendedEpisode:
        """Append ``frames`` (at least one) as an episode of ``task`` (the instruction) with its
        ``outcome``. Raises :class:`LeRobotFormatError` when the dataset at :attr:`root` is of
        another format, frame rate or features, :class:`ValidationError` for an empty episode
        or task."""
        t_start = time.perf_counter()
        if len(frames) == 0:
            raise ValidationError("an episode needs at least one frame", field="frames")
        if frames.fps != self.fps:
            raise ValidationError(f"frames at {frames.fps} frames/s for a dataset at {self.fps}", field="fps")
        if not task.strip():
            raise ValidationError("the task (instruction) is empty", field="task")
        feats = layout.features(frames.joint_names, frames.height, frames.width, self.fps)
        layout.check_dataset_folder(self.root, fps=self.fps)
        self.root.mkdir(parents=True, exist_ok=True)
        n = len(frames)
        images = frames.images()
        stats: dict[str, Stats] = {STATE: vector_stats(frames.states()), ACTION: vector_stats(frames.actions()),
                                   WRIST: image_stats(images), "timestamp": vector_stats(frames.timestamps()),
                                   "frame_index": vector_stats(np.arange(n))}
        clip = self.root / f".episode-{os.getpid()}.mp4"
        try:
            encode_frames(images, clip, fps=self.fps, crf=self.crf, keyframe_interval=self.keyframe_interval)
            with _locked(self.root):
                result = self._append_locked(frames, clip, feats, stats, task, outcome)
        finally:
            clip.unlink(missing_ok=True)
        done = AppendedEpisode(result[0], n, result[1], time.perf_counter() - t_start)
        log.info("lerobot episode appended", dataset=str(self.root), episode_index=done.episode_index, frames=n,
                 success=outcome.success, seconds=round(done.seconds, 3))
        return done

    def _append_locked(self, frames: EpisodeFrames, clip: Path, feats: dict[str, dict[str, Any]],
                       stats: dict[str, Stats], task: str, outcome: EpisodeOutcome) -> tuple[int, int]:
        info = layout.read_info(self.root)
        if info is None:  # a new dataset: its info.json first, so the folder is one from now on
            info = layout.new_info(feats, self.fps, self.robot_type)
            _write_json(self.root / layout.INFO_PATH, info)
        layout.check_compatible(info, feats, self.fps, self.root)
        rows = self._episode_rows()
        if rows and int(info.get("total_episodes", -1)) != len(rows):
            log.warning("lerobot: info.json and the episode rows disagree; the rows are kept", dataset=str(self.root),
                        info_episodes=info.get("total_episodes"), rows=len(rows))
        last = rows[-1] if rows else None
        ep = len(rows)
        first = int(last["dataset_to_index"]) if last else 0
        n = len(frames)
        chunks = int(info.get("chunks_size", layout.CHUNKS_SIZE))
        data_mb = float(info.get("data_files_size_in_mb", layout.DATA_FILES_SIZE_IN_MB))
        video_mb = float(info.get("video_files_size_in_mb", layout.VIDEO_FILES_SIZE_IN_MB))

        # 1. the task
        tasks = self._tasks()
        if task not in tasks:
            tasks.append(task)
            path = self.root / layout.TASKS_PATH
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".tmp")
            pq.write_table(tasks_table(tasks), tmp)
            _replace(tmp, path)
        task_index = tasks.index(task)
        stats["episode_index"] = vector_stats(np.full(n, ep))
        stats["index"] = vector_stats(np.arange(first, first + n))
        stats["task_index"] = vector_stats(np.full(n, task_index))

        # 2. the video
        vkey = f"videos/{WRIST}"
        vslot, keep = FileSlot(), 0
        if last is not None:
            vslot = _slot(last, vkey)
            keep = int(round(float(last[f"{vkey}/to_timestamp"]) * self.fps))
            vpath = self.root / vslot.path(layout.VIDEO_PATH, video_key=WRIST)
            if not vpath.is_file():
                raise LeRobotFormatError(f"{vpath} is missing: the dataset at {self.root} is incomplete")
            if (vpath.stat().st_size + clip.stat().st_size) / MB >= video_mb \
                    or stream_signature(vpath) != stream_signature(clip):
                vslot, keep = vslot.next(chunks), 0
        vpath = self.root / vslot.path(layout.VIDEO_PATH, video_key=WRIST)
        vpath.parent.mkdir(parents=True, exist_ok=True)
        vtmp = vpath.with_name(vpath.name + ".tmp")
        parts: list[tuple[Path, int | None]] = [(vpath, keep)] if keep else []
        join_videos(parts + [(clip, None)], vtmp, fps=self.fps)
        _replace(vtmp, vpath)

        # 3. the frame rows
        dslot = _slot(last, "data") if last is not None else FileSlot()
        dpath = self.root / dslot.path(layout.DATA_PATH)
        table = data_table(frames, episode_index=ep, first_index=first, task_index=task_index)
        if last is not None and dpath.is_file():
            size = dpath.stat().st_size
            in_file = sum(int(r["length"]) for r in rows if _slot(r, "data") == dslot)
            if (size + size / max(in_file, 1) * n) / MB >= data_mb:
                dslot = dslot.next(chunks)
                dpath = self.root / dslot.path(layout.DATA_PATH)
        self._append_rows(dpath, table, keep_below=first)

        # 4. the episode row
        mslot = _slot(last, "meta/episodes") if last is not None else FileSlot()
        mpath = self.root / mslot.path(layout.EPISODES_PATH)
        if mpath.is_file() and mpath.stat().st_size / MB >= data_mb:
            mslot = mslot.next(chunks)
            mpath = self.root / mslot.path(layout.EPISODES_PATH)
        row = {"episode_index": ep, "tasks": [task], "length": n,
               "data/chunk_index": dslot.chunk, "data/file_index": dslot.file,
               "dataset_from_index": first, "dataset_to_index": first + n,
               f"{vkey}/chunk_index": vslot.chunk, f"{vkey}/file_index": vslot.file,
               f"{vkey}/from_timestamp": keep / self.fps, f"{vkey}/to_timestamp": (keep + n) / self.fps,
               "meta/episodes/chunk_index": mslot.chunk, "meta/episodes/file_index": mslot.file,
               "success": bool(outcome.success), "seed": outcome.seed, "failure_stage": outcome.failure_stage,
               "assembly_error_mm": outcome.assembly_error_mm, "rotation_error_deg": outcome.rotation_error_deg}
        schema = episodes_schema({k: (3 if k == WRIST else 1) for k in stats}, (WRIST,))
        same_file = [r for r in rows if _slot(r, "meta/episodes") == mslot]
        mtable = pa.Table.from_pylist([{k: r.get(k) for k in schema.names} for r in same_file]
                                      + [episode_row(row, stats)], schema=schema)
        mpath.parent.mkdir(parents=True, exist_ok=True)
        mtmp = mpath.with_name(mpath.name + ".tmp")
        pq.write_table(mtable, mtmp)
        _replace(mtmp, mpath)

        # 5. statistics and info
        keys = list(stats)
        per_episode = [stats_of_row(r, keys) for r in rows] + [stats]
        _write_json(self.root / layout.STATS_PATH, to_json({k: aggregate([s[k] for s in per_episode]) for k in keys}))
        info.update(total_episodes=ep + 1, total_frames=first + n, total_tasks=len(tasks),
                    splits={"train": f"0:{ep + 1}"})
        _write_json(self.root / layout.INFO_PATH, info)
        return ep, task_index

    @staticmethod
    def _append_rows(path: Path, table: pa.Table, *, keep_below: int) -> None:
        """Rewrite the data file ``path``: its row groups' rows with ``index`` < ``keep_below``,
        then ``table`` as one more row group."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with pq.ParquetWriter(tmp, table.schema, compression="snappy") as out:
            if path.is_file():
                old = pq.ParquetFile(path)
                for g in range(old.num_row_groups):
                    part = old.read_row_group(g)
                    index = np.asarray(part.column("index").to_numpy())
                    if not np.all(index < keep_below):
                        part = part.filter(pa.array(index < keep_below))
                    if part.num_rows:
                        out.write_table(part.cast(table.schema))
            out.write_table(table)
        _replace(tmp, path)

"""LeRobot's dataset format, codebase version v3.0: where each file lives, what ``meta/info.json``
says, and whether a folder holds a dataset this recorder may append to.

A dataset folder::

    meta/info.json                                  fps, features, counts, path templates
    meta/stats.json                                 per-feature statistics over all episodes
    meta/tasks.parquet                              task text → task_index
    meta/episodes/chunk-000/file-000.parquet        one row per episode (where its rows and
                                                    frames are, its statistics, its outcome)
    data/chunk-000/file-000.parquet                 one row per frame, many episodes per file
    videos/<video_key>/chunk-000/file-000.mp4       the frames of many episodes, one after another

Files fill up to :data:`DATA_FILES_SIZE_IN_MB` / :data:`VIDEO_FILES_SIZE_IN_MB`, then the
next file index starts; a chunk folder holds at most :data:`CHUNKS_SIZE` files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cell.core.errors import ConfigError

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
"""Files per chunk folder."""
DATA_FILES_SIZE_IN_MB = 100
"""A data (or episode metadata) parquet file is not grown past this size (MB)."""
VIDEO_FILES_SIZE_IN_MB = 200
"""A video file is not grown past this size (MB)."""

INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
LOCK_NAME = ".lock"
"""The file (in the dataset folder) an appending process holds a lock on."""

STATE = "observation.state"
"""Measured joint positions (rad) in the driver's joint order, then the gripper opening (m)."""
ACTION = "action"
"""Joint position commands (rad), then the gripper opening command (m)."""
WRIST = "observation.images.wrist"
"""The eye-in-hand camera's RGB image (video)."""
GRIPPER_NAME = "gripper_opening"
INDEX_FEATURES: dict[str, str] = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64",
                                  "index": "int64", "task_index": "int64"}
"""The per-frame bookkeeping columns every LeRobot dataset has, with their dtypes."""


class LeRobotFormatError(ConfigError):
    """A folder that is not a LeRobot dataset this recorder can append to (another format or
    version, another frame rate or other features)."""


@dataclass(frozen=True)
class FileSlot:
    """A file position ``chunk-{chunk}/file-{file}`` of the chunked layout."""

    chunk: int = 0
    file: int = 0

    def next(self, chunks_size: int = CHUNKS_SIZE) -> "FileSlot":
        """The file after this one (the next chunk after ``chunks_size`` files)."""
        return FileSlot(self.chunk + 1, 0) if self.file >= chunks_size - 1 else FileSlot(self.chunk, self.file + 1)

    def path(self, template: str, **keys: str) -> str:
        """``template`` (one of the ``*_PATH`` constants) filled in for this slot."""
        return template.format(chunk_index=self.chunk, file_index=self.file, **keys)


def features(joint_names: tuple[str, ...], height: int, width: int, fps: int) -> dict[str, dict[str, Any]]:
    """The ``features`` of ``info.json``: state and action (float32, one entry per joint and the
    gripper), the wrist video (``height`` × ``width`` px, H.264 at ``fps``) and the index columns."""
    names = [*joint_names, GRIPPER_NAME]
    out: dict[str, dict[str, Any]] = {
        STATE: {"dtype": "float32", "shape": [len(names)], "names": list(names)},
        ACTION: {"dtype": "float32", "shape": [len(names)], "names": list(names)},
        WRIST: {"dtype": "video", "shape": [int(height), int(width), 3], "names": ["height", "width", "channels"],
                "info": {"video.height": int(height), "video.width": int(width), "video.codec": "h264",
                         "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": int(fps),
                         "video.channels": 3, "has_audio": False}},
    }
    for key, dtype in INDEX_FEATURES.items():
        out[key] = {"dtype": dtype, "shape": [1], "names": None}
    return out


def new_info(feats: dict[str, dict[str, Any]], fps: int, robot_type: str) -> dict[str, Any]:
    """An ``info.json`` document for an empty dataset with ``feats`` at ``fps``."""
    return {"codebase_version": CODEBASE_VERSION, "robot_type": robot_type, "total_episodes": 0, "total_frames": 0,
            "total_tasks": 0, "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
            "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB, "fps": int(fps), "splits": {},
            "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": feats}


def read_info(root: str | Path) -> dict[str, Any] | None:
    """``meta/info.json`` of the dataset at ``root``; None when there is none. Raises
    :class:`LeRobotFormatError` for a file that is not a v3.0 ``info.json``."""
    path = Path(root) / INFO_PATH
    if not path.is_file():
        return None
    try:
        info = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise LeRobotFormatError(f"{path} is not readable JSON: {exc}") from None
    if not isinstance(info, dict):
        raise LeRobotFormatError(f"{path} is not a JSON object")
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise LeRobotFormatError(f"{root} is a LeRobot dataset of codebase version {info.get('codebase_version')!r}; "
                                 f"this recorder appends to {CODEBASE_VERSION} datasets only (use another lerobot.dir)")
    for key in ("fps", "features", "data_path", "video_path"):
        if key not in info:
            raise LeRobotFormatError(f"{path} has no {key!r}")
    return info


def check_dataset_folder(root: str | Path, *, fps: int) -> None:
    """Refuse, with :class:`LeRobotFormatError`, a ``root`` that cannot take episodes at ``fps``:
    a file, a folder with other things and no ``meta/info.json``, or a dataset of another
    version or frame rate. A missing or empty folder is fine (a new dataset)."""
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise LeRobotFormatError(f"lerobot.dir {root} is a file, not a folder")
    info = read_info(root)
    if info is None:
        if root.is_dir() and any(not p.name.startswith(".") for p in root.iterdir()):  # hidden: lock, clips
            raise LeRobotFormatError(f"lerobot.dir {root} holds files but no {INFO_PATH}: not a LeRobot dataset "
                                     f"(give an empty or new folder)")
        return
    if int(info["fps"]) != int(fps):
        raise LeRobotFormatError(f"the dataset at {root} is at {info['fps']} frames/s; this run records at {fps} "
                                 f"(set lerobot.fps={info['fps']} or use another lerobot.dir)")


def check_compatible(info: dict[str, Any], feats: dict[str, dict[str, Any]], fps: int, root: str | Path) -> None:
    """Refuse, with :class:`LeRobotFormatError`, appending episodes with ``feats`` at ``fps`` to
    the dataset whose ``info`` is given: the frame rate, the feature keys, dtypes, shapes and
    names must all agree."""
    if int(info["fps"]) != int(fps):
        raise LeRobotFormatError(f"the dataset at {root} is at {info['fps']} frames/s, the episode at {fps}")
    have = info["features"]
    if set(have) != set(feats):
        raise LeRobotFormatError(f"the dataset at {root} has features {sorted(have)}, the episode {sorted(feats)}")
    for key, ft in feats.items():
        for field in ("dtype", "shape", "names"):
            if have[key].get(field) != ft[field]:
                raise LeRobotFormatError(f"the dataset at {root} has {key}.{field} = {have[key].get(field)}, "
                                         f"the episode {ft[field]} (use another lerobot.dir)")

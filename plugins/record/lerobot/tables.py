"""The parquet tables of the dataset, with their Arrow schemas: a row per frame
(``data/``), a row per episode (``meta/episodes/``) and a row per task (``meta/tasks.parquet``).

Frame rows: ``observation.state`` and ``action`` as fixed-size float32 lists, ``timestamp``
(float32, s), ``frame_index``, ``episode_index``, ``index`` (over the dataset) and
``task_index`` (int64). Episode rows: LeRobot's ``episode_index``, ``tasks`` (list of strings),
``length``, where the rows are (``data/chunk_index``, ``data/file_index``,
``dataset_from_index``, ``dataset_to_index`` — ``index`` of the first row and one past the
last), where the frames are (``videos/<key>/chunk_index``, ``…/file_index``,
``…/from_timestamp``, ``…/to_timestamp`` in s of the video file), where the row itself is
(``meta/episodes/chunk_index``, ``…/file_index``), the episode's statistics
(``stats/<feature>/<stat>``), and the cell's outcome of the episode: ``success``, ``seed``,
``failure_stage``, ``assembly_error_mm``, ``rotation_error_deg`` (null where unknown).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pyarrow as pa

from cell.plugins.record.lerobot.frames import EpisodeFrames
from cell.plugins.record.lerobot.layout import ACTION, STATE
from cell.plugins.record.lerobot.stats import STAT_NAMES, Stats

OUTCOME_FIELDS: tuple[tuple[str, pa.DataType], ...] = (
    ("success", pa.bool_()), ("seed", pa.int64()), ("failure_stage", pa.string()),
    ("assembly_error_mm", pa.float64()), ("rotation_error_deg", pa.float64()))
"""The cell's columns of an episode row (beside LeRobot's own)."""


def data_schema(dim: int) -> pa.Schema:
    """The frame rows' schema, for state and action vectors of ``dim`` entries."""
    vec = pa.list_(pa.float32(), int(dim))
    return pa.schema([(STATE, vec), (ACTION, vec), ("timestamp", pa.float32()), ("frame_index", pa.int64()),
                      ("episode_index", pa.int64()), ("index", pa.int64()), ("task_index", pa.int64())])


def data_table(frames: EpisodeFrames, *, episode_index: int, first_index: int, task_index: int) -> pa.Table:
    """The frame rows of one episode: ``index`` counts on from ``first_index``."""
    n, dim = len(frames), frames.dim
    vec = pa.list_(pa.float32(), dim)

    def vectors(a: np.ndarray) -> pa.Array:
        return pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(a, np.float32).reshape(-1)), type=vec)

    cols = [vectors(frames.states()), vectors(frames.actions()), pa.array(frames.timestamps(), pa.float32()),
            pa.array(np.arange(n, dtype=np.int64)), pa.array(np.full(n, episode_index, np.int64)),
            pa.array(np.arange(first_index, first_index + n, dtype=np.int64)), pa.array(np.full(n, task_index, np.int64))]
    return pa.Table.from_arrays(cols, schema=data_schema(dim))


def _stat_type(ndim: int, name: str) -> pa.DataType:
    if name == "count":
        return pa.list_(pa.int64())
    t: pa.DataType = pa.float64()
    for _ in range(ndim):
        t = pa.list_(t)
    return t


def episodes_schema(stats_ndim: dict[str, int], video_keys: tuple[str, ...]) -> pa.Schema:
    """The episode rows' schema: ``stats_ndim`` maps each feature with statistics to the number
    of dimensions of its statistics (1 for vectors and scalars, 3 for images)."""
    fields: list[tuple[str, pa.DataType]] = [
        ("episode_index", pa.int64()), ("tasks", pa.list_(pa.string())), ("length", pa.int64()),
        ("data/chunk_index", pa.int64()), ("data/file_index", pa.int64()),
        ("dataset_from_index", pa.int64()), ("dataset_to_index", pa.int64())]
    for key in video_keys:
        fields += [(f"videos/{key}/chunk_index", pa.int64()), (f"videos/{key}/file_index", pa.int64()),
                   (f"videos/{key}/from_timestamp", pa.float64()), (f"videos/{key}/to_timestamp", pa.float64())]
    fields += [("meta/episodes/chunk_index", pa.int64()), ("meta/episodes/file_index", pa.int64())]
    for key, ndim in stats_ndim.items():
        fields += [(f"stats/{key}/{name}", _stat_type(ndim, name)) for name in STAT_NAMES]
    fields += list(OUTCOME_FIELDS)
    return pa.schema(fields)


def episode_row(row: dict[str, Any], stats: dict[str, Stats]) -> dict[str, Any]:
    """``row`` (LeRobot's and the cell's columns) with ``stats`` flattened into
    ``stats/<feature>/<stat>`` columns of plain lists."""
    out = dict(row)
    for key, s in stats.items():
        for name in STAT_NAMES:
            out[f"stats/{key}/{name}"] = np.asarray(s[name]).tolist()
    return out


def stats_of_row(row: dict[str, Any], keys: list[str]) -> dict[str, Stats]:
    """The statistics of ``keys`` back from an episode row read from parquet."""
    return {key: {name: np.asarray(row[f"stats/{key}/{name}"]) for name in STAT_NAMES} for key in keys}


def tasks_table(tasks: list[str]) -> pa.Table:
    """``meta/tasks.parquet``: ``task_index`` (int64) and ``task`` (the text), one row per task
    in index order, with the pandas metadata that makes ``task`` the index of the frame
    ``pandas.read_parquet`` returns (how LeRobot reads it)."""
    table = pa.table({"task_index": pa.array(np.arange(len(tasks), dtype=np.int64)), "task": pa.array(tasks, pa.string())})
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
                     "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})

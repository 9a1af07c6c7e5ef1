"""BOP ``models_info.json`` and ``models/obj_XXXXXX.ply`` for the block set.

BOP stores models in millimetres: ``diameter``, ``min_*``, ``size_*`` and the translations of
``symmetries_discrete`` (flattened row-major 4×4) and ``offset`` of ``symmetries_continuous``
are in the chosen ``units`` (``'mm'`` for BOP, ``'m'`` for in-memory use).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from cell.core.blocks.catalog import BlockSpec, all_blocks
from cell.core.blocks.mesh import unit_scale
from cell.core.blocks.vocabulary import COLORS, check_color


def block_models_info(spec: BlockSpec, units: str = "mm") -> dict[str, Any]:
    """The ``models_info.json`` entry of one block (lengths in ``units``)."""
    s = unit_scale(units)
    lo, _ = spec.mesh.bounds
    ext = spec.mesh.extents
    info: dict[str, Any] = {
        "diameter": float(spec.diameter * s),
        "min_x": float(lo[0] * s), "min_y": float(lo[1] * s), "min_z": float(lo[2] * s),
        "size_x": float(ext[0] * s), "size_y": float(ext[1] * s), "size_z": float(ext[2] * s),
    }
    if spec.symmetries.discrete:
        flat = []
        for S in spec.symmetries.discrete:
            A = np.array(S, dtype=np.float64)
            A[:3, 3] *= s
            flat.append([float(v) for v in np.round(A, 12).reshape(-1)])
        info["symmetries_discrete"] = flat
    if spec.symmetries.continuous:
        info["symmetries_continuous"] = [
            {"axis": [float(v) for v in c.axis], "offset": [float(v * s) for v in c.offset]}
            for c in spec.symmetries.continuous]
    return info


def models_info(units: str = "mm") -> dict[int, dict[str, Any]]:
    """BOP ``models_info`` of the whole block set, keyed by ``obj_id`` (1-based, the order of
    :data:`~cell.core.blocks.vocabulary.BLOCK_TYPES`)."""
    return {spec.type_id: block_models_info(spec, units) for spec in all_blocks()}


def write_models_info(path: str | Path, units: str = "mm") -> Path:
    """Write :func:`models_info` as JSON (keys become strings, as in BOP)."""
    path = Path(path)
    path.write_text(json.dumps({str(k): v for k, v in models_info(units).items()}, indent=2))
    return path


MODELS_EVAL_SPACING = 0.001
"""Spacing (m) of the ``models_eval`` points: area-uniform surface samples about 1 mm apart (an ADI computed on them as BOP does, nearest point to nearest point, agrees with :func:`cell.core.metrics.adi` within 0.35 mm on poses a few millimetres off; on the 2 mm spacing it read 0.4–0.7 mm high)."""


def write_bop_models(models_dir: str | Path, *, color: str | None = None, eval_dir: str | Path | None = None) -> Path:
    """Write ``obj_XXXXXX.ply`` (mm, flat-shaded with vertex normals, optional vertex colour
    from :data:`~cell.core.blocks.vocabulary.COLORS`) and ``models_info.json`` into
    ``models_dir``; and into ``eval_dir`` (default: ``models_eval`` beside it) the same surfaces
    resampled to points about :data:`MODELS_EVAL_SPACING` apart, with their ``models_info.json``:
    the models BOP's ``pose_error`` computes ADD and ADI on (on the 8 corners of a box, ADI
    matches corners only and overstates the error)."""
    d = Path(models_dir)
    d.mkdir(parents=True, exist_ok=True)
    ev = Path(eval_dir) if eval_dir is not None else d.parent / "models_eval"
    ev.mkdir(parents=True, exist_ok=True)
    rgb = COLORS[check_color(color)] if color is not None else None
    for spec in all_blocks():
        spec.mesh.write_ply(d / f"obj_{spec.type_id:06d}.ply", units="mm", color=rgb, normals=True)
        spec.mesh.write_point_ply(ev / f"obj_{spec.type_id:06d}.ply", MODELS_EVAL_SPACING, units="mm", seed=spec.type_id)
    write_models_info(d / "models_info.json", units="mm")
    write_models_info(ev / "models_info.json", units="mm")
    return d

"""BOP-format files of a ``cell datagen`` dataset: layout, JSON records, depth and mask PNGs.

Layout (BOP, one shard = one scene folder)::

    DIR/dataset.json                   cell metadata: format, per split seed / images / config
    DIR/camera.json                    BOP camera (fx, fy, cx, cy, width, height, depth_scale)
    DIR/models/obj_XXXXXX.ply          block meshes in mm with vertex normals, models_info.json (diameter, extents, symmetries)
    DIR/models_eval/obj_XXXXXX.ply     the surfaces as points 1 mm apart (what ADD / ADI are computed on)
    DIR/<split>/<scene:06d>/rgb/<im:06d>.jpg|png
    DIR/<split>/<scene:06d>/depth/<im:06d>.png     uint16, depth_mm = value · depth_scale
    DIR/<split>/<scene:06d>/mask_visib/<im:06d>_<gt:06d>.png
    DIR/<split>/<scene:06d>/scene_camera.json, scene_gt.json, scene_gt_info.json
    DIR/<split>/<scene:06d>/scene_grounding.json   cell: this shard's part of the COCO file
    DIR/grounding_<split>.json                     COCO grounding annotations (MDETR refexp style)

BOP units: translations in mm, rotations row-major 3×3 (model → camera).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

FORMAT = "cell-datagen/2"
"""The format written into ``dataset.json`` (this layout, ``px_count_all`` over the whole silhouette as
BOP counts it); generation resumes only a folder of this format."""
DATASET_FILE = "dataset.json"


def scene_name(shard: int) -> str:
    """Folder name of shard ``shard`` (BOP scene id)."""
    return f"{shard:06d}"


def rgb_name(im_id: int, ext: str) -> str:
    """File name of an RGB image inside ``rgb/``."""
    return f"{im_id:06d}.{ext}"


def mask_name(im_id: int, gt_id: int) -> str:
    """File name of a visible mask inside ``mask_visib/``."""
    return f"{im_id:06d}_{gt_id:06d}.png"


def write_json(path: Path, obj: Any, *, indent: int | None = None) -> None:
    """Write JSON atomically (temp file + rename)."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(obj, indent=indent))
    os.replace(tmp, path)


def read_json(path: Path) -> Any:
    """Read a JSON file."""
    return json.loads(Path(path).read_text())


def camera_json(K: np.ndarray, width: int, height: int, depth_scale: float) -> dict[str, Any]:
    """BOP ``camera.json`` content."""
    return {"cx": float(K[0, 2]), "cy": float(K[1, 2]), "fx": float(K[0, 0]), "fy": float(K[1, 1]),
            "width": int(width), "height": int(height), "depth_scale": float(depth_scale)}


def scene_camera_entry(K: np.ndarray, T_world_cam: np.ndarray, depth_scale: float) -> dict[str, Any]:
    """One image of ``scene_camera.json``: ``cam_K``, ``depth_scale`` and the world → camera
    transform ``cam_R_w2c`` / ``cam_t_w2c`` (mm)."""
    T_cw = np.linalg.inv(T_world_cam)
    return {"cam_K": [float(v) for v in K.reshape(-1)], "depth_scale": float(depth_scale),
            "cam_R_w2c": [float(v) for v in T_cw[:3, :3].reshape(-1)],
            "cam_t_w2c": [float(v) * 1000.0 for v in T_cw[:3, 3]]}


def gt_entry(obj_id: int, T_cam_obj: np.ndarray) -> dict[str, Any]:
    """One instance of ``scene_gt.json`` (``cam_t_m2c`` in mm)."""
    return {"obj_id": int(obj_id), "cam_R_m2c": [float(v) for v in T_cam_obj[:3, :3].reshape(-1)],
            "cam_t_m2c": [float(v) * 1000.0 for v in T_cam_obj[:3, 3]]}


def pose_from_gt(entry: dict[str, Any]) -> np.ndarray:
    """4×4 T_cam_obj in **metres** from a ``scene_gt.json`` instance."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(entry["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
    T[:3, 3] = np.asarray(entry["cam_t_m2c"], dtype=np.float64) / 1000.0
    return T


def K_from_camera(entry: dict[str, Any]) -> np.ndarray:
    """3×3 camera matrix of a ``scene_camera.json`` entry."""
    return np.asarray(entry["cam_K"], dtype=np.float64).reshape(3, 3)


def encode_depth(depth_m: np.ndarray, depth_scale_mm: float) -> np.ndarray:
    """uint16 depth image: value = depth_mm / depth_scale (0 = no measurement; clipped)."""
    v = np.round(depth_m.astype(np.float64) * 1000.0 / depth_scale_mm)
    return np.clip(v, 0, 65535).astype(np.uint16)


def read_depth(path: Path, depth_scale_mm: float) -> np.ndarray:
    """Depth in metres (float32) from a BOP depth PNG."""
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise FileNotFoundError(path)
    return raw.astype(np.float32) * np.float32(depth_scale_mm / 1000.0)


def read_rgb(path: Path) -> np.ndarray:
    """H×W×3 uint8 RGB."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(path)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_mask(path: Path) -> np.ndarray:
    """H×W bool mask."""
    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise FileNotFoundError(path)
    return m > 127


def write_png(path: Path, img: np.ndarray, level: int = 3) -> None:
    """Write a PNG (grey, uint16 or BGR); raise OSError if OpenCV cannot write it."""
    if not cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, level]):
        raise OSError(f"could not write {path}")


def write_rgb(path: Path, rgb: np.ndarray, jpg_quality: int) -> None:
    """Write RGB as JPEG (``jpg_quality`` > 0) or PNG."""
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpg_quality)] if path.suffix == ".jpg" else [cv2.IMWRITE_PNG_COMPRESSION, 3]
    if not cv2.imwrite(str(path), bgr, params):
        raise OSError(f"could not write {path}")


def split_scenes(root: Path, split: str) -> list[Path]:
    """Finished scene folders of a split, sorted (temporary folders are skipped)."""
    d = Path(root) / split
    if not d.is_dir():
        return []
    return sorted(p for p in d.iterdir() if p.is_dir() and p.name.isdigit())


def read_json_roundtrip(obj: Any) -> Any:
    """``obj`` after a JSON round trip (tuples → lists), to compare with what was read back."""
    return json.loads(json.dumps(obj))

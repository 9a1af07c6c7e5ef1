"""The dataset's entry for bop_toolkit's ``dataset_params.py``, measured from its files.

bop_toolkit (``bop_toolkit_lib/dataset_params.py``) knows a dataset by three hard-coded
entries: its object ids (``get_model_params``: ``obj_ids``), the objects evaluated with ADI
(``symmetric_obj_ids``), and per split the image size, the extensions and the ranges of
camera–object distance, azimuth and elevation (``get_split_params``). A split of rendered
physically-based images is the split type ``pbr``: its folder is ``<split>_pbr`` (BOP's
``train_pbr/``) and its RGB images are JPEG.

:func:`dataset_params` reads those values from a dataset folder; :func:`write_dataset_params`
keeps them in ``DIR/dataset_params.json``; :func:`python_entry` prints them as the lines a
user adds to ``dataset_params.py`` (docs/datagen.md, "Reading the data with bop_toolkit").
Ranges follow bop_toolkit's units: distances in mm, angles in rad; the azimuth and elevation
are those of the camera centre seen from each object's origin, in the world frame
(z up: elevation 0 is level with the object, π/2 straight above it).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from cell.core.datagen import bop

PARAMS_FILE = "dataset_params.json"
"""Where :func:`write_dataset_params` keeps the entry, beside ``dataset.json``."""

PBR_SUFFIX = "_pbr"
"""BOP's split-type suffix for physically-based renders (``train_pbr/``)."""

BOP_SPLITS: tuple[str, ...] = ("train", "val", "test")
"""BOP's split names; a folder is ``<split>`` or ``<split>_<split type>``."""

ERROR_TYPES: tuple[str, ...] = ("ad", "add", "adi", "vsd", "mssd", "mspd", "proj")
"""The bop_toolkit pose-error functions that apply: every one needs models and depth, which
the dataset has."""


def split_folder(split: str, *, physically_based: bool) -> str:
    """The folder name of ``split``: BOP's ``train_pbr`` for a physically-based training split,
    else ``split`` unchanged (a name that already carries a split type is kept)."""
    if physically_based and split == "train":
        return split + PBR_SUFFIX
    return split


def split_name_and_type(folder: str) -> tuple[str, str | None]:
    """``("train", "pbr")`` for ``train_pbr``; ``(folder, None)`` for a folder without a BOP
    split type (``val``, or a name of the user's own such as ``calib``)."""
    m = re.fullmatch(r"(train|val|test)_([a-z0-9]+)", folder)
    return (m.group(1), m.group(2)) if m else (folder, None)


def _symmetric(entry: dict[str, Any]) -> bool:
    return bool(entry.get("symmetries_discrete")) or bool(entry.get("symmetries_continuous"))


def _split_params(root: Path, folder: str) -> dict[str, Any]:
    """Image size, extensions, scene ids and measured view ranges of one split folder."""
    scenes = bop.split_scenes(root, folder)
    dist: list[float] = []
    azim: list[float] = []
    elev: list[float] = []
    rgb_exts: set[str] = set()
    for sd in scenes:
        cams = bop.read_json(sd / "scene_camera.json")
        gts = bop.read_json(sd / "scene_gt.json")
        rgb_exts |= {p.suffix for p in (sd / "rgb").iterdir() if p.suffix in (".jpg", ".png")}
        for im_key, gt_list in gts.items():
            cam = cams[im_key]
            R_cw = np.asarray(cam["cam_R_w2c"], float).reshape(3, 3)
            t_cw = np.asarray(cam["cam_t_w2c"], float)
            c_world = -R_cw.T @ t_cw  # camera centre in the world, mm
            for g in gt_list:
                t_co = np.asarray(g["cam_t_m2c"], float)
                dist.append(float(np.linalg.norm(t_co)))
                o_world = R_cw.T @ (t_co - t_cw)  # object origin in the world, mm
                v = c_world - o_world
                n = float(np.linalg.norm(v))
                if n > 0:
                    azim.append(math.atan2(v[1], v[0]) % (2 * math.pi))
                    elev.append(math.asin(max(-1.0, min(1.0, v[2] / n))))
    cam_all = bop.read_json(root / "camera.json")
    size = [int(cam_all["width"]), int(cam_all["height"])]
    name, split_type = split_name_and_type(folder)

    def rng(v: list[float]) -> list[float] | None:
        return [round(min(v), 4), round(max(v), 4)] if v else None

    return {"split": name, "split_type": split_type, "folder": folder,
            "scene_ids": [int(sd.name) for sd in scenes], "im_size": size,
            "rgb_ext": next(iter(rgb_exts)) if len(rgb_exts) == 1 else sorted(rgb_exts),
            "depth_ext": ".png", "im_modalities": ["rgb", "depth"],
            "depth_range": rng(dist), "azimuth_range": rng(azim), "elev_range": rng(elev),
            "supported_error_types": list(ERROR_TYPES)}


def dataset_params(root: str | Path, name: str | None = None) -> dict[str, Any]:
    """The bop_toolkit entry of the dataset at ``root``: ``name`` (default: the folder's name),
    ``obj_ids`` and ``symmetric_obj_ids`` from ``models/models_info.json``, and per split folder
    (the keys of ``dataset.json``) what :func:`_split_params` measures."""
    root = Path(root)
    info = bop.read_json(root / "models" / "models_info.json")
    obj_ids = sorted(int(k) for k in info)
    meta = bop.read_json(root / bop.DATASET_FILE)
    return {"name": name or root.resolve().name,
            "obj_ids": obj_ids,
            "symmetric_obj_ids": [i for i in obj_ids if _symmetric(info[str(i)])],
            "models": "models", "models_eval": "models_eval",
            "splits": {folder: _split_params(root, folder) for folder in meta["splits"]}}


def write_dataset_params(root: str | Path) -> Path:
    """Measure the entry (:func:`dataset_params`) and write ``DIR/dataset_params.json`` (without
    the name, which is the folder's: a dataset copied elsewhere keeps a byte-identical file)."""
    root = Path(root)
    path = root / PARAMS_FILE
    params = dataset_params(root)
    del params["name"]  # bop_toolkit names a dataset by its folder: the file stays the same when the folder moves
    bop.write_json(path, params, indent=1)
    return path


def python_entry(params: dict[str, Any]) -> str:
    """The lines to add to bop_toolkit's ``dataset_params.py`` for ``params`` (a
    :func:`dataset_params` dict), as Python source: the two dictionary items of
    ``get_model_params`` and the ``elif`` branch of ``get_split_params``."""
    n = params["name"]
    lines = [f"# cell dataset {n!r}: generated by `cell datagen params`; add these to bop_toolkit_lib/dataset_params.py",
             "",
             "# get_model_params(): one item in the obj_ids dict and one in the symmetric_obj_ids dict",
             f"{n!r}: {params['obj_ids']!r},",
             f"{n!r}: {params['symmetric_obj_ids']!r},",
             "",
             "# get_split_params(): a branch of the if/elif chain on dataset_name",
             f"elif dataset_name == {n!r}:"]
    first = True
    for sp in params["splits"].values():
        kind = "is None" if sp["split_type"] is None else f"== {sp['split_type']!r}"
        cond = f"split == {sp['split']!r} and split_type {kind}"
        lines.append(f"    {'if' if first else 'elif'} {cond}:")
        first = False
        lines.append(f"        p['scene_ids'] = {sp['scene_ids']!r}")
        lines.append(f"        p['im_size'] = {tuple(sp['im_size'])!r}")
        for key in ("depth_range", "azimuth_range", "elev_range"):
            v = sp[key]
            lines.append(f"        p[{key!r}] = {tuple(v) if v is not None else None!r}")
        if sp["rgb_ext"] != ".jpg" and sp["split_type"] == "pbr":
            lines.append(f"        rgb_ext = {sp['rgb_ext']!r}")
        elif sp["rgb_ext"] == ".jpg" and sp["split_type"] != "pbr":
            lines.append("        rgb_ext = '.jpg'")
    lines.append(f"    supported_error_types = {list(ERROR_TYPES)!r}")
    return "\n".join(lines) + "\n"


def params_problems(root: str | Path) -> list[str]:
    """How ``DIR/dataset_params.json`` disagrees with the dataset's files (empty: it agrees, or
    the dataset predates the file). Checked by ``cell datagen check``."""
    root = Path(root)
    path = root / PARAMS_FILE
    if not path.exists():
        return []
    try:
        stored = bop.read_json(path)
        want = dataset_params(root)
    except Exception as exc:  # noqa: BLE001 - reported, never a traceback
        return [f"{PARAMS_FILE}: unreadable or not measurable ({type(exc).__name__}: {exc})"]
    probs = []
    for folder, sp in want["splits"].items():
        if sp["split_type"] == "pbr" and sp["rgb_ext"] not in (".jpg", []):
            probs.append(f"{folder}: a pbr split's RGB images must be JPEG (bop_toolkit reads .jpg), found {sp['rgb_ext']}")
    for key in ("obj_ids", "symmetric_obj_ids"):
        if stored.get(key) != want[key]:
            probs.append(f"{PARAMS_FILE}: {key} {stored.get(key)} but models_info.json gives {want[key]}")
    for folder, sp in want["splits"].items():
        have = stored.get("splits", {}).get(folder)
        if have is None:
            probs.append(f"{PARAMS_FILE}: split {folder!r} missing")
            continue
        for key in ("split", "split_type", "scene_ids", "im_size", "rgb_ext"):
            if have.get(key) != sp[key]:
                probs.append(f"{PARAMS_FILE}: split {folder!r} {key} {have.get(key)!r}, the files give {sp[key]!r}")
        for key in ("depth_range", "azimuth_range", "elev_range"):
            a, b = have.get(key), sp[key]
            if (a is None) != (b is None) or (a is not None and np.abs(np.subtract(a, b)).max() > 1e-3):
                probs.append(f"{PARAMS_FILE}: split {folder!r} {key} {a!r}, the files give {b!r}")
    return probs

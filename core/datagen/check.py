"""``cell datagen check``: validate a dataset folder and list every problem found.

Checks: ``dataset.json`` and ``camera.json`` present and well-formed; ``models/`` with
``models_info.json`` and ``models_eval/`` for every obj_id; per scene folder the three BOP JSON files with the same
image ids, every rgb / depth / mask_visib file present and of the image size; boxes inside the
image; rotations orthonormal with det +1, translations in front of the camera; visible masks
agree with ``bbox_visib`` and ``px_count_visib``; ``visib_fract`` in [0, 1]; the grounding file:
unique ids, files present, spans inside captions, one target and one base box per image
matching the BOP instance, valid 4×4 assembly poses; a physically-based training split named
``train_pbr``; ``dataset_params.json`` (the bop_toolkit entry) agreeing with the files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.datagen import bop, bop_params
from cell.core.datagen.fields import (
    GROUNDING_ANNOTATION,
    GROUNDING_FILE,
    GROUNDING_IMAGE,
    SCENE_CAMERA,
    SCENE_GT,
    SCENE_GT_INFO,
    missing_fields,
)

ROT_TOL = 1e-4


def _pose_problem(T: np.ndarray) -> str | None:
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return "not a finite 4×4 matrix"
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > ROT_TOL or abs(np.linalg.det(R) - 1) > ROT_TOL:
        return "rotation not orthonormal with det +1"
    if np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        return "last row is not [0 0 0 1]"
    return None


def _box_inside(b: list[int], W: int, H: int) -> bool:
    x, y, w, h = b
    return x >= 0 and y >= 0 and w > 0 and h > 0 and x + w <= W and y + h <= H


def check_dataset(root: str | Path, *, max_images: int | None = None, check_masks: bool = True) -> list[str]:
    """Problems found in the dataset at ``root`` (empty list: valid). ``max_images`` limits the
    per-image file checks per split (None: all)."""
    root = Path(root)
    probs: list[str] = []
    meta_path = root / bop.DATASET_FILE
    if not meta_path.exists():
        return [f"{meta_path}: missing (not a cell dataset)"]
    try:
        meta = bop.read_json(meta_path)
        splits = meta["splits"]
    except Exception as exc:  # noqa: BLE001 - report, do not crash
        return [f"{meta_path}: unreadable ({exc})"]
    try:
        cam = bop.read_json(root / "camera.json")
        W, H = int(cam["width"]), int(cam["height"])
    except Exception as exc:  # noqa: BLE001
        return probs + [f"camera.json: missing or malformed ({exc})"]
    try:
        info = bop.read_json(root / "models" / "models_info.json")
        for i in range(1, len(BLOCK_TYPES) + 1):
            e = info.get(str(i))
            if e is None or not e.get("diameter", 0) > 0:
                probs.append(f"models/models_info.json: obj_id {i} missing or without diameter")
            for folder in ("models", "models_eval"):
                if not (root / folder / f"obj_{i:06d}.ply").exists():
                    probs.append(f"{folder}/obj_{i:06d}.ply: missing")
    except Exception as exc:  # noqa: BLE001
        probs.append(f"models/models_info.json: missing or malformed ({exc})")
    if not isinstance(splits, dict):
        return probs + [f"{meta_path}: 'splits' must map split names to their records, got {type(splits).__name__}"]
    for split, sm in splits.items():
        if not isinstance(sm, dict):
            probs.append(f"{meta_path}: split {split!r} must be a record, got {type(sm).__name__}")
            continue
        try:
            probs += _check_split(root, split, sm, W, H, max_images, check_masks)
        except Exception as exc:  # noqa: BLE001 - a malformed dataset is reported, never a traceback
            probs.append(f"{split}: malformed ({type(exc).__name__}: {exc})")
        cfg = sm.get("config")
        renderer = cfg.get("renderer") if isinstance(cfg, dict) else None
        pbr_name = bop_params.split_folder(split, physically_based=True)
        if renderer == "blender" and pbr_name != split:
            probs.append(f"{split}: rendered physically based, so BOP tools look for it in {pbr_name}/")
    probs += bop_params.params_problems(root)
    return probs


def file_complete(path: Path) -> bool:
    """Whether an image file ends the way its format ends (JPEG: the EOI marker ``FF D9``; PNG:
    the ``IEND`` chunk): a file cut short by an interrupted write or copy does not, although a
    decoder may still return part of it."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 16))
            tail = f.read()
    except OSError:
        return False
    suffix = path.suffix.lower()
    if suffix in (".jpg", ".jpeg"):
        return tail.rstrip(b"\x00").endswith(b"\xff\xd9")
    if suffix == ".png":
        return b"IEND" in tail
    return size > 0


def _check_split(root: Path, split: str, sm: dict[str, Any], W: int, H: int, max_images: int | None,
                 check_masks: bool) -> list[str]:
    probs: list[str] = []
    scenes = bop.split_scenes(root, split)
    if not sm.get("complete"):
        on_disk = sum(len(list((sd / "rgb").glob("*.*"))) for sd in scenes)
        probs.append(f"{split}: incomplete ({on_disk} of {sm.get('images')} images on disk); rerun datagen to finish it")
    n_checked = 0
    bop_gt: dict[tuple[int, int], list[dict[str, Any]]] = {}
    n_images = 0
    for sd in scenes:
        rel = f"{split}/{sd.name}"
        try:
            cams = bop.read_json(sd / "scene_camera.json")
            gts = bop.read_json(sd / "scene_gt.json")
            infos = bop.read_json(sd / "scene_gt_info.json")
        except Exception as exc:  # noqa: BLE001
            probs.append(f"{rel}: BOP json missing or malformed ({exc})")
            continue
        if not (set(cams) == set(gts) == set(infos)):
            probs.append(f"{rel}: scene_camera / scene_gt / scene_gt_info have different image ids")
        bad_keys = [k for k in gts if not str(k).isdigit()]
        for k in bad_keys:
            probs.append(f"{rel}/scene_gt.json: image id {k!r} is not an integer")
        n_images += len(gts) - len(bad_keys)
        if not (sd / "scene_grounding.json").exists():
            probs.append(f"{rel}/scene_grounding.json: missing (the scene's part of the grounding file)")
        for key in sorted((k for k in gts if str(k).isdigit()), key=int):
            im = int(key)
            bad = _record_problems(rel, key, cams, gts, infos)
            if bad:
                probs += bad
                n_checked += 1
                continue
            try:
                probs += _check_image(sd, rel, key, im, cams, gts, infos, bop_gt, W, H, check_masks,
                                      files=max_images is None or n_checked < max_images)
            except Exception as exc:  # noqa: BLE001 - name the image and the problem, never a traceback
                probs.append(f"{rel} image {im}: malformed annotation ({type(exc).__name__}: {exc})")
            n_checked += 1
    if n_images != sm.get("images") and sm.get("complete"):
        probs.append(f"{split}: dataset.json says {sm.get('images')} images, found {n_images}")
    probs += _check_grounding(root, split, bop_gt, W, H)
    return probs


def _record_problems(rel: str, key: str, cams: dict, gts: dict, infos: dict) -> list[str]:
    """Missing or ill-typed fields of one image's records in the three BOP files, each naming
    its file, image, instance and field."""
    probs = missing_fields(cams.get(key), SCENE_CAMERA, f"{rel}/scene_camera.json", f"image {key}")
    for name, recs, rules in (("scene_gt.json", gts.get(key), SCENE_GT), ("scene_gt_info.json", infos.get(key), SCENE_GT_INFO)):
        if not isinstance(recs, list):
            probs.append(f"{rel}/{name} image {key}: is a {type(recs).__name__}, not a list of instances")
            continue
        for g, rec in enumerate(recs):
            probs += missing_fields(rec, rules, f"{rel}/{name}", f"image {key} gt {g}")
    return probs


def _check_image(sd: Path, rel: str, key: str, im: int, cams: dict, gts: dict, infos: dict, bop_gt: dict,
                 W: int, H: int, check_masks: bool, files: bool) -> list[str]:
    """Problems of one image's BOP records (and, with ``files``, its files)."""
    probs: list[str] = []
    bop_gt[(int(sd.name), im)] = gts[key]
    where = f"{rel} image {im}"
    c = cams.get(key, {})
    K = np.asarray(c.get("cam_K", [0] * 9), dtype=float).reshape(3, 3)
    if not (K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1):
        probs.append(f"{where}: bad cam_K")
    if len(infos.get(key, [])) != len(gts[key]):
        probs.append(f"{where}: scene_gt and scene_gt_info differ in length")
        return probs
    for g, (gt, inf) in enumerate(zip(gts[key], infos[key])):
        if not 1 <= int(gt.get("obj_id", 0)) <= len(BLOCK_TYPES):
            probs.append(f"{where} gt {g}: obj_id {gt.get('obj_id')} unknown")
        T = bop.pose_from_gt(gt)
        pp = _pose_problem(T)
        if pp:
            probs.append(f"{where} gt {g}: pose {pp}")
        elif T[2, 3] <= 0:
            probs.append(f"{where} gt {g}: object behind the camera (t_z = {T[2, 3]:.3f} m)")
        vf = inf.get("visib_fract", -1)
        if not 0 <= vf <= 1:
            probs.append(f"{where} gt {g}: visib_fract {vf} outside [0, 1]")
        if inf["px_count_visib"] > 0 and not _box_inside(inf["bbox_visib"], W, H):
            probs.append(f"{where} gt {g}: bbox_visib {inf['bbox_visib']} outside the {W}×{H} image")
        if inf["px_count_visib"] > inf["px_count_all"]:
            probs.append(f"{where} gt {g}: px_count_visib > px_count_all")
    if files:
        probs += _check_files(sd, im, gts[key], infos[key], W, H, where, check_masks)
    return probs


def _check_files(sd: Path, im: int, gts: list, infos: list, W: int, H: int, where: str, check_masks: bool) -> list[str]:
    import cv2
    probs: list[str] = []
    rgbs = list((sd / "rgb").glob(f"{im:06d}.*"))
    if not rgbs:
        probs.append(f"{where}: rgb file missing")
    else:
        img = cv2.imread(str(rgbs[0]), cv2.IMREAD_COLOR)
        if img is None or img.shape[:2] != (H, W):
            probs.append(f"{where}: rgb unreadable or not {W}×{H}")
        elif not file_complete(rgbs[0]):
            probs.append(f"{where}: rgb file {rgbs[0].name} is cut short (truncated)")
    dpath = sd / "depth" / f"{im:06d}.png"
    d = cv2.imread(str(dpath), cv2.IMREAD_UNCHANGED) if dpath.exists() else None
    if d is None or d.shape != (H, W) or d.dtype != np.uint16:
        probs.append(f"{where}: depth missing, unreadable or not uint16 {W}×{H}")
    elif not file_complete(dpath):
        probs.append(f"{where}: depth file {dpath.name} is cut short (truncated)")
    if not check_masks:
        return probs
    for g, inf in enumerate(infos):
        mp = sd / "mask_visib" / bop.mask_name(im, g)
        m = cv2.imread(str(mp), cv2.IMREAD_GRAYSCALE) if mp.exists() else None
        if m is None or m.shape != (H, W):
            probs.append(f"{where} gt {g}: mask_visib missing or not {W}×{H}")
            continue
        visible = m > 127
        n = int(visible.sum())
        if n != inf["px_count_visib"]:
            probs.append(f"{where} gt {g}: mask has {n} px, px_count_visib says {inf['px_count_visib']}")
        if n:
            ys, xs = np.nonzero(visible)
            box = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
            if np.abs(np.array(box) - np.array(inf["bbox_visib"])).max() > 1:
                probs.append(f"{where} gt {g}: mask box {box} disagrees with bbox_visib {inf['bbox_visib']}")
    return probs


def _check_grounding(root: Path, split: str, bop_gt: dict, W: int, H: int) -> list[str]:
    path = root / f"grounding_{split}.json"
    try:
        g = bop.read_json(path)
    except Exception as exc:  # noqa: BLE001
        return [f"{path.name}: missing or malformed ({exc})"]
    top = missing_fields(g, GROUNDING_FILE, path.name)
    if top:
        return top
    probs: list[str] = []
    images = [im for im in g["images"] if not missing_fields(im, GROUNDING_IMAGE, path.name)]
    needed = {k: GROUNDING_ANNOTATION[k] for k in ("id", "image_id", "category_id", "bbox", "role")}
    anns = [a for a in g["annotations"] if not missing_fields(a, needed, path.name)]
    for k, im in enumerate(g["images"]):
        probs += missing_fields(im, GROUNDING_IMAGE, path.name, f"image {im.get('id', k) if isinstance(im, dict) else k}")
    for k, a in enumerate(g["annotations"]):  # segmentation and area are checked below, with the mask
        probs += missing_fields(a, needed, path.name, f"annotation {a.get('id', k) if isinstance(a, dict) else k}")
    try:
        cats = {c["id"] for c in g["categories"]}
    except Exception as exc:  # noqa: BLE001
        return probs + [f"{path.name}: categories malformed ({type(exc).__name__}: {exc})"]
    ids = [im["id"] for im in images]
    if len(set(ids)) != len(ids):
        probs.append(f"{path.name}: duplicate image ids")
    if len(images) != len(bop_gt):
        probs.append(f"{path.name}: {len(images)} images, the BOP scenes have {len(bop_gt)}")
    if len({a["id"] for a in anns}) != len(anns):
        probs.append(f"{path.name}: duplicate annotation ids")
    if any(int(a["id"]) < 1 for a in anns):
        probs.append(f"{path.name}: annotation ids must count from 1 (pycocotools takes 0 for unmatched)")
    by_img: dict[int, list[dict[str, Any]]] = {}
    for a in anns:
        by_img.setdefault(a["image_id"], []).append(a)
    for im in images:
        where = f"{path.name} image {im['id']}"
        cap = im.get("caption", "")
        if not cap:
            probs.append(f"{where}: empty caption")
        if not (root / im["file_name"]).exists():
            probs.append(f"{where}: {im['file_name']} missing")
        for name in ("T_cam_assembly", "T_cam_target", "T_cam_base"):
            pp = _pose_problem(np.asarray(im.get(name, np.zeros((4, 4))), dtype=float))
            if pp:
                probs.append(f"{where}: {name} {pp}")
        tpe = im.get("tokens_positive_eval")
        if not (isinstance(tpe, list) and len(tpe) == 2 and all(
                isinstance(p, list) and all(isinstance(sp, list) and len(sp) == 2 for sp in p) for p in tpe)):
            probs.append(f"{where}: tokens_positive_eval is not one list of [start, end] spans per phrase")
        gts = bop_gt.get((im.get("scene_id"), im.get("im_id")))
        roles = {}
        for a in by_img.get(im["id"], []):
            if a["category_id"] not in cats:
                probs.append(f"{where} ann {a['id']}: unknown category {a['category_id']}")
            seg = a.get("segmentation")
            if not (isinstance(seg, dict) and seg.get("size") == [H, W] and sum(seg.get("counts", [])) == H * W
                    and sum(seg["counts"][1::2]) == a.get("area")):
                probs.append(f"{where} ann {a['id']}: segmentation is not the RLE of a {W}×{H} mask of its area")
            if not _box_inside(a["bbox"], W, H):
                probs.append(f"{where} ann {a['id']}: box {a['bbox']} outside the image")
            for s, e in a.get("tokens_positive", []):
                if not 0 <= s < e <= len(cap):
                    probs.append(f"{where} ann {a['id']}: span [{s}, {e}) outside the caption ({len(cap)} chars)")
                elif cap[s:e] != a.get("phrase"):
                    probs.append(f"{where} ann {a['id']}: phrase {a.get('phrase')!r} ≠ caption[{s}:{e}]")
            if a["role"] in ("target", "base"):
                if a["role"] in roles:
                    probs.append(f"{where}: two {a['role']} boxes")
                roles[a["role"]] = a
                if not a.get("tokens_positive"):
                    probs.append(f"{where}: {a['role']} box without tokens_positive")
            if gts is not None:
                gi = a.get("gt_id", -1)
                if not 0 <= gi < len(gts) or gts[gi]["obj_id"] != a["category_id"]:
                    probs.append(f"{where} ann {a['id']}: gt_id {gi} does not match scene_gt")
        for r in ("target", "base"):
            if r not in roles:
                probs.append(f"{where}: no {r} box")
    return probs

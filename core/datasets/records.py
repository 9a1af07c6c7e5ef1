"""Pose records of a ``cell datagen`` folder (BOP layout): per image the file paths,
intrinsics, instruction, and every annotated block's type, role, visible box and true pose in
the camera frame, plus the true assembly pose. Shared by Table II (:mod:`cell.core.evaluation.pose`)
and the pose trainers."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.errors import ValidationError


@dataclass(frozen=True)
class ImageRecord:
    """One image of a datagen split: file paths, K, instruction and the ground truth
    (poses 4×4 m camera frame; boxes xyxy px; ``gt_ids`` index ``scene_gt``)."""

    index: int
    rgb_path: Path
    depth_path: Path
    mask_dir: Path
    im_id: int
    K: np.ndarray
    width: int
    height: int
    instruction: str
    action: str
    T_cam_assembly: np.ndarray
    instances: list[dict]  # {gt_id, type, role, box_xyxy, T, visib_fract}
    T_world_cam: np.ndarray = field(default_factory=lambda: np.eye(4))


def find_split_dirs(root: Path | str) -> list[Path]:
    """Scene folders of a dataset folder: ``root/<split>/<scene>`` (any split) or ``root`` being
    a split folder itself. Several folders joined by commas (``data/train,data/train_d435i``):
    the scene folders of each, in that order."""
    parts = [p.strip() for p in str(root).split(",") if p.strip()]
    if len(parts) > 1:
        return [sd for p in parts for sd in find_split_dirs(Path(p))]
    root = Path(parts[0] if parts else root)
    if not root.is_dir():
        raise ValidationError(f"dataset folder {root} does not exist", field="data")
    scenes = sorted(p for p in root.glob("*/*") if p.is_dir() and p.name.isdigit() and (p / "scene_gt.json").exists())
    if not scenes:
        scenes = sorted(p for p in root.glob("*") if p.is_dir() and p.name.isdigit() and (p / "scene_gt.json").exists())
    if not scenes:
        raise ValidationError(f"{root} holds no finished datagen scene folders (*/NNNNNN/scene_gt.json)", field="data")
    return scenes


def read_records(root: Path, max_images: int = 0, scenes: list[Path] | None = None) -> list[ImageRecord]:
    """All image records of a dataset folder (or of the given scene folders), in (scene, im_id)
    order."""
    out: list[ImageRecord] = []
    for sd in (scenes if scenes is not None else find_split_dirs(root)):
        gts = json.loads((sd / "scene_gt.json").read_text())
        infos = json.loads((sd / "scene_gt_info.json").read_text())
        cams = json.loads((sd / "scene_camera.json").read_text())
        gr = json.loads((sd / "scene_grounding.json").read_text())
        anns: dict[int, list[dict]] = {}
        for a in gr["annotations"]:
            anns.setdefault(a["image_id"], []).append(a)
        for img in gr["images"]:
            key = str(img["im_id"])
            depth_scale = float(cams[key]["depth_scale"])
            insts = []
            for a in anns.get(img["id"], []):
                g = gts[key][a["gt_id"]]
                T = np.eye(4)
                T[:3, :3] = np.asarray(g["cam_R_m2c"], float).reshape(3, 3)
                T[:3, 3] = np.asarray(g["cam_t_m2c"], float) / 1000.0
                x, y, w, h = infos[key][a["gt_id"]]["bbox_visib"]
                if w < 2 or h < 2:
                    continue
                insts.append({"gt_id": a["gt_id"], "type": BLOCK_TYPES[g["obj_id"] - 1], "role": a["role"],
                              "box_xyxy": np.array([x, y, x + w, y + h], float), "T": T,
                              "visib_fract": float(a["visib_fract"]), "phrase": str(a.get("phrase") or "")})
            T_wc: np.ndarray = np.eye(4)
            if "cam_R_w2c" in cams[key]:  # BOP: world → camera, mm
                T_cw = np.eye(4)
                T_cw[:3, :3] = np.asarray(cams[key]["cam_R_w2c"], float).reshape(3, 3)
                T_cw[:3, 3] = np.asarray(cams[key]["cam_t_w2c"], float) / 1000.0
                T_wc = np.linalg.inv(T_cw)
            rgbs = list((sd / "rgb").glob(f"{img['im_id']:06d}.*"))
            out.append(ImageRecord(index=int(img["id"]), rgb_path=rgbs[0], depth_path=sd / "depth" / f"{img['im_id']:06d}.png",
                                   mask_dir=sd / "mask_visib", im_id=int(img["im_id"]),
                                   K=np.asarray(img["K"], float), width=int(img["width"]), height=int(img["height"]),
                                   instruction=img["caption"], action=img.get("action") or "",
                                   T_cam_assembly=np.asarray(img["T_cam_assembly"], float), instances=insts,
                                   T_world_cam=T_wc))
            out[-1].instances.sort(key=lambda d: d["gt_id"])
            object.__setattr__(out[-1], "_depth_scale", depth_scale)
            if max_images and len(out) >= max_images:
                return out
    return out

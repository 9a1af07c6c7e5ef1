"""Adapter from a ``cell datagen`` dataset (BOP layout + COCO grounding file) to cached LanPose
training arrays.

For every annotated block with visible fraction ≥ ``min_visib_fract`` it crops ``variants``
dynamically zoomed-in ROIs (variant 0 of the evaluation cache is the plain GT-box ROI) and
computes the GDR-Net targets: the visible mask, the object coordinates by back-projecting the
depth (``XYZ_BP``; normalised x̃ = x/0.1 m + 0.5, in the view-canonical symmetric frame), the
surface-region labels, the allocentric rotation and SITE. For every image it records the
instruction, the target / base instances and ``T_cam_assembly`` (metres, OpenCV camera).
The cache is a plain ``.npz`` (no pickles).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import structlog

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.datasets.records import find_split_dirs, read_records
from cell.core.errors import UsageError
from cell.plugins.pose.lanpose.config import XYZ_SCALE, ZoomConfig
from cell.plugins.pose.lanpose.geometry import region_labels, symmetry_transforms
from cell.plugins.pose.lanpose.translation import roi_affine, roi_from_box, site_targets

log = structlog.get_logger(__name__)


def _imread(path: Path, flags: int) -> np.ndarray:
    """``cv2.imread`` that raises instead of returning None for a missing or undecodable file."""
    img = cv2.imread(str(path), flags)
    if img is None:
        raise UsageError(f"cannot read image {path}")
    return img


def crop_rgb(rgb: np.ndarray, roi: np.ndarray, res: int) -> np.ndarray:
    """res×res×3 uint8 crop of the ROI (c_x, c_y, s, …) with bilinear interpolation; outside →
    black."""
    return cv2.warpAffine(rgb, roi_affine(roi, res), (res, res), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))


def _cell_pixels(roi: np.ndarray, G: int, W: int, H: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    g = (np.arange(G) + 0.5) / G - 0.5
    u = np.floor(roi[0] + roi[2] * g).astype(int)
    v = np.floor(roi[1] + roi[2] * g).astype(int)
    uu, vv = np.meshgrid(u, v)
    inside = (uu >= 0) & (uu < W) & (vv >= 0) & (vv < H)
    return np.clip(uu, 0, W - 1), np.clip(vv, 0, H - 1), inside


def allo_rotation(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Allocentric rotation Rcᵀ·R of an egocentric R at translation t (m)."""
    r = t / np.linalg.norm(t)
    axis = np.cross([0.0, 0.0, 1.0], r)
    s = np.linalg.norm(axis)
    if s < 1e-9:
        return R.copy()
    k = axis / s
    c = r[2]
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    Rc = np.eye(3) + s * Kx + (1 - c) * Kx @ Kx
    return Rc.T @ R


def geo_targets(depth: np.ndarray, mask: np.ndarray, K: np.ndarray, T: np.ndarray, S: np.ndarray, roi: np.ndarray,
                G: int, block_type: str, n_regions: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Visible mask G×G uint8, normalised XYZ G×G×3 float16 (canonical frame T·S) and region
    labels G×G uint8 at the ROI's G×G cells (nearest pixel)."""
    H, W = depth.shape
    uu, vv, inside = _cell_pixels(roi, G, W, H)
    m = inside & mask[vv, uu] & (depth[vv, uu] > 0)
    z = depth[vv, uu]
    x = (uu + 0.5 - K[0, 2]) * z / K[0, 0]
    y = (vv + 0.5 - K[1, 2]) * z / K[1, 1]
    Xc = np.stack([x, y, z], -1).reshape(-1, 3)
    Tc = T @ S
    p = (Xc - Tc[:3, 3]) @ Tc[:3, :3]  # Rᵀ (X − t)
    xyz = np.clip(p / XYZ_SCALE + 0.5, 0, 1).reshape(G, G, 3)
    reg = region_labels(p, block_type, n_regions).reshape(G, G)
    xyz[~m] = 0
    reg[~m] = 0
    return m.astype(np.uint8), xyz.astype(np.float16), reg


def build_cache(root: Path, out: Path, *, res: int = 64, G: int = 32, n_regions: int = 16, variants: int = 3,
                zoom: ZoomConfig = ZoomConfig(), min_visib_fract: float = 0.3, seed: int = 0, max_images: int = 0,
                plain_first: bool = False, progress: bool = True, scenes: list[Path] | None = None
                ) -> dict[str, np.ndarray]:
    """Crop and annotate every usable instance of the dataset at ``root`` (or of ``scenes``) and
    save the arrays to ``out`` (.npz). ``plain_first``: variant 0 is the undisturbed GT-box ROI
    (evaluation)."""
    recs = read_records(root, max_images, scenes)
    rng = np.random.default_rng(seed)
    A: dict[str, list] = {k: [] for k in ("rgb", "mask", "xyz", "region", "roi", "R_allo", "R", "t", "site", "type",
                                          "image", "role", "variant")}
    I: dict[str, list] = {k: [] for k in ("K", "size", "T_asm", "T_target", "T_base", "target_type", "base_type",
                                          "instruction", "index", "target_inst", "base_inst", "box_target", "box_base")}
    it = recs
    if progress:
        from tqdm import tqdm
        it = tqdm(recs, desc="lanpose cache", unit="img", mininterval=5)
    for ii, rec in enumerate(it):
        roles = {d["role"]: d for d in rec.instances}
        if "target" not in roles or "base" not in roles:
            continue
        bgr = _imread(rec.rgb_path, cv2.IMREAD_COLOR)
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        raw = _imread(rec.depth_path, cv2.IMREAD_UNCHANGED)
        depth = raw.astype(np.float32) * np.float32(getattr(rec, "_depth_scale") / 1000.0)
        H, W = depth.shape
        img_idx = len(I["K"])
        first = {}
        for inst in rec.instances:
            if inst["role"] == "other" and inst["visib_fract"] < min_visib_fract:
                continue
            mask = _imread(rec.mask_dir / f"{rec.im_id:06d}_{inst['gt_id']:06d}.png", cv2.IMREAD_GRAYSCALE) > 127
            T = inst["T"]
            R_allo = allo_rotation(T[:3, :3], T[:3, 3])
            Ss = symmetry_transforms(inst["type"])
            k = int(np.argmax(np.einsum("ij,kji->k", R_allo, Ss[:, :3, :3])))
            for v in range(variants):
                if plain_first and v == 0:
                    roi = roi_from_box(inst["box_xyxy"], zoom.pad_scale, max_side=max(W, H))
                else:
                    sc = 1 + rng.uniform(-zoom.scale_ratio, zoom.scale_ratio)
                    sh = tuple(rng.uniform(-zoom.shift_ratio, zoom.shift_ratio, 2))
                    roi = roi_from_box(inst["box_xyxy"], zoom.pad_scale, sc, sh, max_side=max(W, H))
                m, xyz, reg = geo_targets(depth, mask, rec.K, T, Ss[k], roi, G, inst["type"], n_regions)
                if inst["role"] in ("target", "base") and v == 0:
                    first[inst["role"]] = len(A["rgb"])
                A["rgb"].append(crop_rgb(rgb, roi, res))
                A["mask"].append(m)
                A["xyz"].append(xyz)
                A["region"].append(reg)
                A["roi"].append(roi.astype(np.float32))
                A["R_allo"].append(R_allo.astype(np.float32))
                A["R"].append(T[:3, :3].astype(np.float32))
                A["t"].append(T[:3, 3].astype(np.float32))
                A["site"].append(site_targets(T[:3, 3], rec.K, roi, res))
                A["type"].append(BLOCK_TYPES.index(inst["type"]))
                A["image"].append(img_idx)
                A["role"].append({"other": 0, "target": 1, "base": 2}[inst["role"]])
                A["variant"].append(v)
        I["K"].append(rec.K.astype(np.float32))
        I["size"].append(np.array([W, H], np.float32))
        I["T_asm"].append(rec.T_cam_assembly.astype(np.float32))
        I["T_target"].append(roles["target"]["T"].astype(np.float32))
        I["T_base"].append(roles["base"]["T"].astype(np.float32))
        I["target_type"].append(BLOCK_TYPES.index(roles["target"]["type"]))
        I["base_type"].append(BLOCK_TYPES.index(roles["base"]["type"]))
        I["instruction"].append(rec.instruction)
        I["index"].append(rec.index)
        I["target_inst"].append(first["target"])
        I["base_inst"].append(first["base"])
        I["box_target"].append(roles["target"]["box_xyxy"].astype(np.float32))
        I["box_base"].append(roles["base"]["box_xyxy"].astype(np.float32))
    arrays = {k: np.stack(v) for k, v in A.items() if k not in ()}
    arrays.update({f"img_{k}": (np.array(v) if k == "instruction" else np.stack(v)) for k, v in I.items()})
    arrays["img_instruction"] = np.array(I["instruction"], dtype=np.str_)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp.npz")
    members: dict[str, Any] = arrays  # Any: mypy would also match the ** mapping to savez's allow_pickle
    np.savez(tmp, **members)
    tmp.replace(out)  # atomic: a concurrent reader never sees a half-written cache
    log.info("lanpose cache written", path=str(out), instances=len(A["rgb"]), images=len(I["K"]))
    return arrays


def concat_caches(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate per-scene caches, offsetting the image and instance indices."""
    out: dict[str, list[np.ndarray]] = {k: [] for k in parts[0]}
    n_img = n_inst = 0
    for A in parts:
        for k, v in A.items():
            if k == "image":
                v = v + n_img
            elif k in ("img_target_inst", "img_base_inst"):
                v = v + n_inst
            out[k].append(v)
        n_img += len(A["img_K"])
        n_inst += len(A["rgb"])
    return {k: np.concatenate(v) for k, v in out.items()}


def scene_cache(sd: Path, cache_dir: Path, **params: object) -> dict[str, np.ndarray]:
    """The cache of one finished scene folder (built on first use; seeded per scene)."""
    key = json.dumps({"scene": str(Path(sd).resolve()), **{k: str(v) for k, v in params.items()}}, sort_keys=True)
    p = Path(cache_dir) / f"scene-{hashlib.sha1(key.encode()).hexdigest()[:16]}.npz"
    if p.exists():
        return load_cache(p)
    seed = int(params.pop("seed", 0)) * 100003 + int(Path(sd).name)  # type: ignore[call-overload]
    return build_cache(Path(sd).parent.parent, p, seed=seed, scenes=[Path(sd)], progress=False, **params)  # type: ignore[arg-type]


def cache_path(root: Path, cache_dir: Path, **params: object) -> Path:
    """A cache file name unique to the dataset folder, its scene count and the crop parameters."""
    scenes = find_split_dirs(root)
    key = json.dumps({"root": str(Path(root).resolve()), "scenes": len(scenes), **{k: str(v) for k, v in params.items()}},
                     sort_keys=True)
    return Path(cache_dir) / f"lanpose-{hashlib.sha1(key.encode()).hexdigest()[:12]}.npz"


def load_cache(path: Path) -> dict[str, np.ndarray]:
    """Load a cache written by :func:`build_cache` (no pickles)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}

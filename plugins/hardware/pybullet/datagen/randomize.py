"""Image-side domain randomisation: light, background, partial occluders, colour jitter,
sensor noise and blur. Each function takes a seeded ``numpy.random.Generator`` so one image's
randomisation depends only on its own seed.

Frames: ``T_world_cam`` is the OpenCV camera pose in the world (m); the floor is the world
plane z = 0. Images are H×W×3 uint8 RGB, depth H×W float32 metres (0 = no measurement).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from cell.plugins.hardware.pybullet.datagen.config import (BackgroundConfig, LightConfig, OcclusionConfig,
                                      PhotometricConfig)

BACKGROUND_SEG = -1
"""Segmentation value of background (floor) pixels."""
OCCLUDER_SEG = -2
"""Segmentation value of pixels covered by a synthetic occluder card."""


def sample_lighting(rng: np.random.Generator, cfg: LightConfig):  # type: ignore[no-untyped-def]
    """A random :class:`~cell.plugins.hardware.pybullet.camera.Lighting` (direction in the
    world frame, pointing towards the light)."""
    from cell.plugins.hardware.pybullet.camera import Lighting
    el = np.deg2rad(rng.uniform(*cfg.elevation_deg))
    az = rng.uniform(-np.pi, np.pi)
    direction = (float(np.cos(el) * np.cos(az)), float(np.cos(el) * np.sin(az)), float(np.sin(el)))
    c = rng.uniform(1.0 - cfg.color_jitter, 1.0, size=3)
    color = (float(c[0]), float(c[1]), float(c[2]))
    return Lighting(direction=direction, color=color, distance=2.0,
                    ambient=float(rng.uniform(*cfg.ambient)), diffuse=float(rng.uniform(*cfg.diffuse)),
                    specular=float(rng.uniform(*cfg.specular)), shadow=bool(rng.uniform() < cfg.p_shadow))


@lru_cache(maxsize=1)
def _textures() -> tuple[np.ndarray, ...]:
    from cell.plugins.hardware.pybullet.textures import texture_paths
    out = []
    for p in texture_paths():
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"cannot read the texture image {p}")
        img = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0
        out.append(img / max(float(img.mean()), 1e-3))  # unit mean: a pattern to tint
    return tuple(out)


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """H×W×3 camera-frame rays through pixel centres, with z = 1 (so depth = ray scale)."""
    return _pixel_rays(tuple(float(v) for v in K.reshape(-1)), int(width), int(height))


@lru_cache(maxsize=4)
def _pixel_rays(K9: tuple, width: int, height: int) -> np.ndarray:
    K = np.asarray(K9).reshape(3, 3)
    u = np.arange(width, dtype=np.float32) + 0.5
    v = np.arange(height, dtype=np.float32) + 0.5
    uu, vv = np.meshgrid(u, v)
    return np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu)], axis=-1)


def composite_background(rgb: np.ndarray, depth: np.ndarray, seg: np.ndarray, K: np.ndarray,
                         T_world_cam: np.ndarray, lighting, rng: np.random.Generator,  # type: ignore[no-untyped-def]
                         cfg: BackgroundConfig, far: float = 3.0) -> None:
    """Fill the pixels that see nothing (``seg == BACKGROUND_SEG``) with the floor z = 0:
    exact ray–plane depth (m) and a tinted texture or flat colour with Lambert shading. In place."""
    bg = seg == BACKGROUND_SEG
    if not bg.any():
        return
    H, W = seg.shape
    rays = pixel_rays(K, W, H)[bg]  # N×3 camera
    R, c = T_world_cam[:3, :3].astype(np.float32), T_world_cam[:3, 3].astype(np.float32)
    d = rays @ R.T  # world directions (not unit, camera z = 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.where(d[:, 2] < -1e-6, -c[2] / d[:, 2], np.inf)
    hit = np.isfinite(lam) & (lam < far)
    base = (rng.uniform(*cfg.value_range) * rng.uniform(1 - cfg.tint, 1 + cfg.tint, size=3)).astype(np.float32)
    if rng.uniform() < cfg.p_texture:
        tex = _textures()[int(rng.integers(len(_textures())))]
        scale = float(rng.uniform(*cfg.texture_scale_m))
        xy = c[None, :2] + np.where(hit, lam, 0.0)[:, None] * d[:, :2]
        th = tex.shape[0]
        iu = (np.floor(xy[:, 0] / scale * th).astype(np.int64)) % th
        iv = (np.floor(xy[:, 1] / scale * th).astype(np.int64)) % th
        col = tex[iv, iu] * base[None, :]
    else:
        col = np.repeat(base[None, :], len(lam), axis=0)
    ldir = np.asarray(lighting.direction if lighting is not None and lighting.direction is not None
                      else (0.0, 0.0, 1.0), dtype=np.float32)
    ldir = ldir / np.linalg.norm(ldir)
    amb = lighting.ambient if lighting is not None and lighting.ambient is not None else 0.6
    dif = lighting.diffuse if lighting is not None and lighting.diffuse is not None else 0.35
    shade = amb + dif * max(float(ldir[2]), 0.0)
    col = np.clip(col * shade, 0, 255)
    col[~hit] = base * 0.3
    rgb[bg] = col.astype(np.uint8)
    depth[bg] = np.where(hit, lam, 0.0).astype(np.float32)


@dataclass(frozen=True)
class Occluder:
    """A fronto-parallel card at depth ``z`` (m) covering ``mask`` (H×W bool)."""

    mask: np.ndarray
    z: float


def add_occluders(rgb: np.ndarray, depth: np.ndarray, seg: np.ndarray, body_ids: list[int],
                  rng: np.random.Generator, cfg: OcclusionConfig) -> list[Occluder]:
    """Paste up to ``cfg.max_occluders`` cards over blocks (bodies ``body_ids``), keeping at
    least ``cfg.min_visib_keep`` of every block's visible pixels. Writes rgb, depth (the card's
    depth, in front of what it covers) and ``seg = OCCLUDER_SEG`` in place."""
    out: list[Occluder] = []
    if rng.uniform() >= cfg.p_occluder or not body_ids:
        return out
    H, W = seg.shape
    n = int(rng.integers(1, cfg.max_occluders + 1))
    counts = {b: int(np.count_nonzero(seg == b)) for b in body_ids}
    for _ in range(n):
        cand = [b for b in body_ids if counts[b] > 0]
        if not cand:
            break
        b = cand[int(rng.integers(len(cand)))]
        ys, xs = np.nonzero(seg == b)
        x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
        f = rng.uniform(*cfg.size_frac)
        w, h = max(4.0, f * (x1 - x0) * rng.uniform(0.7, 1.4)), max(4.0, f * (y1 - y0) * rng.uniform(0.7, 1.4))
        # centre on the box border region so the card covers a part, not the middle only
        cx = rng.uniform(x0, x1)
        cy = rng.uniform(y0, y1)
        card = np.zeros((H, W), np.uint8)
        if rng.uniform() < 0.5:
            cv2.ellipse(card, (int(cx), int(cy)), (int(w / 2), int(h / 2)), float(rng.uniform(0, 180)), 0, 360, 1, -1)
        else:
            ang = rng.uniform(0, np.pi)
            rect = cv2.boxPoints(((float(cx), float(cy)), (float(w), float(h)), float(np.degrees(ang))))
            cv2.fillConvexPoly(card, rect.astype(np.int32), 1)
        m = card.astype(bool)
        ok = all(counts[o] == 0 or np.count_nonzero((seg == o) & ~m) >= cfg.min_visib_keep * counts[o]
                 for o in body_ids)
        valid = depth[m]
        valid = valid[valid > 0]
        if not ok or valid.size == 0:
            continue
        z = float(valid.min() * rng.uniform(0.75, 0.92))
        colour = rng.uniform(20, 235, size=3)
        tex = _textures()[int(rng.integers(len(_textures())))]
        th = tex.shape[0]
        yy, xx = np.nonzero(m)
        pat = tex[(yy // 2) % th, (xx // 2) % th] * colour[None, :]
        rgb[m] = np.clip(pat, 0, 255).astype(np.uint8)
        depth[m] = z
        seg[m] = OCCLUDER_SEG
        out.append(Occluder(m, z))
        counts = {o: int(np.count_nonzero(seg == o)) for o in body_ids}
    return out


def tint_region(rgb: np.ndarray, region: np.ndarray, rng: np.random.Generator, amount: float) -> None:
    """Multiply each channel of the pixels in ``region`` by a factor in [1 − amount, 1 + amount]."""
    if amount <= 0 or not region.any():
        return
    f = rng.uniform(1.0 - amount, 1.0 + amount, size=3)
    tinted = cv2.multiply(rgb, (float(f[0]), float(f[1]), float(f[2]), 0.0))
    cv2.copyTo(tinted, region.astype(np.uint8), rgb)


def photometric(rgb: np.ndarray, rng: np.random.Generator, cfg: PhotometricConfig) -> np.ndarray:
    """Moderate HSV colour jitter, brightness / contrast, Gaussian noise and optional blur.
    Returns a new H×W×3 uint8 image; no geometric change."""
    hue = rng.uniform(-cfg.hue_deg, cfg.hue_deg) * 256.0 / 360.0
    sat = rng.uniform(1 - cfg.saturation, 1 + cfg.saturation)
    con = rng.uniform(1 - cfg.contrast, 1 + cfg.contrast)
    bri = rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)
    sigma = rng.uniform(*cfg.noise_std)
    blur = rng.uniform() < cfg.p_blur
    blur_sigma = rng.uniform(*cfg.blur_sigma)
    noise_seed = int(rng.integers(2**31 - 1))
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL)
    lut_h = ((np.arange(256) + hue) % 256).astype(np.uint8)
    lut_s = np.clip(np.arange(256) * sat, 0, 255).astype(np.uint8)
    h, s_, v = cv2.split(hsv)
    img = cv2.cvtColor(cv2.merge([cv2.LUT(h, lut_h), cv2.LUT(s_, lut_s), v]), cv2.COLOR_HSV2RGB_FULL)
    mean = float(img.mean())
    # (x − m)·c·b + m·b  =  x·(c·b) + m·b·(1 − c)
    img = cv2.convertScaleAbs(img, alpha=con * bri, beta=mean * bri * (1.0 - con))
    if sigma > 0:
        cv2.setRNGSeed(noise_seed)
        noise = np.empty(img.shape, np.int16)
        # the opencv stubs type mean and stddev as arrays; cv2 takes scalars for them too
        cv2.randn(noise, 0, float(sigma))  # type: ignore[call-overload]
        img = cv2.add(img.astype(np.int16), noise)
        img = np.clip(img, 0, 255).astype(np.uint8)
    if blur:
        img = cv2.GaussianBlur(img, (0, 0), float(blur_sigma))
    return img

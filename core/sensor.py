"""A RealSense D435i as a sensor: what its depth and colour streams do to an ideal render
(numpy and OpenCV only: the simulator and the data generator both apply it).

:func:`d435i_depth` turns exact rendered depth (metres along the optical axis, colour-aligned)
into what the D4xx active-stereo pipeline delivers, in the order the physics acts:

1. **disparity** ``d = f_ir · B / z`` with the stereo baseline ``B`` = 50 mm and the IR
   imagers' focal length ``f_ir`` (≈ 430 px at 848 × 480);
2. **disparity noise**: white sub-pixel noise plus a smooth, spatially correlated field (the
   "waves" on a flat wall), together ``sigma_subpixel`` px RMS; in depth that is an RMS error
   of ``z² · sigma_subpixel / (f_ir · B)``, 0.93 mm at 0.5 m and 3.7 mm at 1 m with the
   defaults, inside the datasheet's ≤ 2 % at 2 m;
3. **sub-pixel quantisation** of the disparity (1/32 px) and **depth units** of 1 mm;
4. **invalid pixels (0)**: the occlusion shadow (background the second imager cannot see,
   beside the left edge of nearer surfaces, ``f_ir · B · (1/z_near − 1/z_far)`` px wide),
   flying pixels at depth discontinuities (half dropped, half mixed between the two depths),
   grazing surfaces, very dark surfaces, closer than ``min_z``, and a few random dropouts;
5. **registration**: the depth image shifted by a random whole-pixel offset of about one pixel
   against the colour image (the depth-to-colour extrinsics are never exact).

:func:`d435i_color` applies the colour imager's: auto exposure and white balance (global and
per-channel gains), vignetting, slight lens blur, shot and read noise, and JPEG compression.

Every effect has a parameter in :class:`D435iModel`; the sources of the figures are listed in
``docs/simulation.md``. The model works on the colour camera's grid (the registered depth that
``rs.align`` delivers); the shadow is computed with the stereo baseline in that grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cell.core.errors import ValidationError

SENSORS = ("ideal", "d435i")
"""Camera models the simulator and ``cell datagen`` offer."""


@dataclass(frozen=True)
class D435iModel:
    """Parameters of the D435i model (SI units, pixels of the stated imager).

    ``baseline`` (m) and ``ir_focal_px`` of the stereo pair; ``sigma_subpixel``: disparity
    noise, px RMS, of which ``correlated_fraction`` of the variance is a smooth field with a
    correlation length of ``correlation_px`` (colour pixels); ``subpixel_steps``: disparity
    quantisation (steps per pixel); ``depth_unit`` (m); ``min_z`` / ``max_z`` (m): range;
    ``flying_jump`` (m): a neighbour difference above which a pixel is on a discontinuity, of
    which ``flying_drop`` are dropped and the rest mixed; ``grazing_deg``: surfaces seen more
    obliquely are invalid; ``dark_level``: grey level (0–255) below which a surface returns no
    depth; ``dropout``: fraction of pixels lost at random (in small blobs);
    ``registration_px``: RMS of the depth-to-colour offset. ``scale`` multiplies every noise
    and dropout figure (0.5×, 1×, 2× for sensitivity studies; 0 gives the ideal depth back
    quantised to ``depth_unit``)."""

    baseline: float = 0.050
    ir_focal_px: float = 430.0
    sigma_subpixel: float = 0.08
    correlated_fraction: float = 0.5
    correlation_px: float = 24.0
    subpixel_steps: int = 32
    depth_unit: float = 0.001
    min_z: float = 0.28
    max_z: float = 10.0
    flying_jump: float = 0.008
    flying_drop: float = 0.5
    grazing_deg: float = 80.0
    dark_level: float = 12.0
    dropout: float = 0.002
    registration_px: float = 0.7
    scale: float = 1.0

    def __post_init__(self) -> None:
        if self.baseline <= 0 or self.ir_focal_px <= 0 or self.depth_unit <= 0:
            raise ValidationError("baseline, ir_focal_px and depth_unit must be positive", field="baseline")
        if self.scale < 0 or self.sigma_subpixel < 0:
            raise ValidationError("scale and sigma_subpixel must be ≥ 0", field="scale")
        if not 0.0 <= self.correlated_fraction <= 1.0:
            raise ValidationError("correlated_fraction must be in [0, 1]", field="correlated_fraction")

    def depth_rms(self, z: float | np.ndarray) -> float | np.ndarray:
        """Expected RMS depth error (m) at distance ``z`` (m) from the disparity noise."""
        return self.scale * self.sigma_subpixel * np.square(z) / (self.ir_focal_px * self.baseline)


def check_sensor(name: str) -> str:
    """``name`` if it is a known camera model, else :class:`ValidationError`."""
    if name not in SENSORS:
        raise ValidationError(f"unknown sensor {name!r}; choose one of {', '.join(SENSORS)}", field="sensor",
                              value=name)
    return name


def _smooth_field(shape: tuple[int, int], length_px: float, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean, unit-RMS random field with correlation length ``length_px``."""
    h, w = shape
    f = max(int(length_px // 4), 1)
    small: np.ndarray = rng.standard_normal((h // f + 3, w // f + 3)).astype(np.float32)
    small = cv2.GaussianBlur(small, (0, 0), sigmaX=max(length_px / f / 2.0, 0.5))
    field = cv2.resize(small, (w + 2 * f, h + 2 * f), interpolation=cv2.INTER_CUBIC)[f:f + h, f:f + w]
    field -= field.mean()
    return field / max(float(field.std()), 1e-9)


def occlusion_shadow(z: np.ndarray, f_px: float, baseline: float) -> np.ndarray:
    """Pixels (bool H×W) the second imager, ``baseline`` m to the right (+x), cannot see:
    pixel u of a row is hidden when a pixel to its right, once shifted by its disparity
    ``f_px · baseline / z``, lands on or left of it. ``z`` in m, 0 = no surface."""
    h, w = z.shape
    valid = z > 0
    d = np.where(valid, f_px * baseline / np.where(valid, z, 1.0), 0.0)
    u = np.arange(w, dtype=np.float64)[None, :]
    x2 = np.where(valid, u - d, np.inf)                      # where each pixel lands in the second view
    rev_min = np.minimum.accumulate(x2[:, ::-1], axis=1)[:, ::-1]
    right_min = np.full_like(x2, np.inf)
    right_min[:, :-1] = rev_min[:, 1:]                        # min over the pixels strictly to the right
    return valid & (right_min < x2 - 1e-6)


def _normals_cos(z: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """|cos| of the angle between each pixel's surface normal (from depth) and its view ray."""
    h, w = z.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    X = (u - cx) / fx * z
    Y = (v - cy) / fy * z
    P = np.stack([X, Y, z], axis=-1)
    du = np.zeros_like(P)
    dv = np.zeros_like(P)
    du[:, 1:-1] = P[:, 2:] - P[:, :-2]
    dv[1:-1] = P[2:] - P[:-2]
    n = np.cross(du, dv)
    nn = np.linalg.norm(n, axis=-1)
    ray = P / np.maximum(np.linalg.norm(P, axis=-1, keepdims=True), 1e-9)
    cos = np.abs(np.sum(n * ray, axis=-1)) / np.maximum(nn, 1e-12)
    cos[nn == 0] = 1.0
    return cos


def d435i_depth(depth: np.ndarray, rng: np.random.Generator, intrinsics: tuple[float, float, float, float],
                model: D435iModel = D435iModel(), rgb: np.ndarray | None = None) -> np.ndarray:
    """The D435i's registered depth (float32 m, 0 = invalid) for ideal ``depth`` (m, 0 = no
    surface) on the colour grid with ``intrinsics`` = (fx, fy, cx, cy); ``rgb`` (uint8) lets
    very dark surfaces drop out. Deterministic given ``rng``."""
    z = np.asarray(depth, dtype=np.float64)
    if z.ndim != 2:
        raise ValidationError(f"depth must be H×W, got shape {z.shape}", field="depth")
    fx, fy, cx, cy = intrinsics
    s = model.scale
    h, w = z.shape
    valid = np.isfinite(z) & (z > 0)
    z = np.where(valid, z, 0.0)
    disp = np.where(valid, model.ir_focal_px * model.baseline / np.where(valid, z, 1.0), 0.0)
    sig = model.sigma_subpixel * s
    if sig > 0:
        white = rng.standard_normal((h, w)) * np.sqrt(1.0 - model.correlated_fraction)
        smooth = _smooth_field((h, w), model.correlation_px, rng) * np.sqrt(model.correlated_fraction)
        disp = disp + sig * (white + smooth)
    q = float(model.subpixel_steps)
    disp = np.round(disp * q) / q
    with np.errstate(divide="ignore"):
        zn = np.where(valid & (disp > 0), model.ir_focal_px * model.baseline / np.where(disp > 0, disp, 1.0), 0.0)
    bad = ~valid | (zn < model.min_z) | (zn > model.max_z)
    # occlusion shadow (on the ideal geometry, in colour pixels: disparity × fx / f_ir)
    bad |= occlusion_shadow(z, fx, model.baseline) & valid
    # flying pixels on discontinuities
    if s > 0:
        zp = np.pad(z, 1, mode="edge")
        nb = np.stack([zp[1:-1, :-2], zp[1:-1, 2:], zp[:-2, 1:-1], zp[2:, 1:-1]])
        jump = np.max(np.abs(nb - z[None]), axis=0) > model.flying_jump
        edge = jump & valid
        r = rng.random((h, w))
        drop = edge & (r < min(1.0, model.flying_drop * s))
        mixed = edge & ~drop & (r < min(1.0, model.flying_drop * s) + 0.5 * min(1.0, s))
        far = np.max(np.where(nb > 0, nb, 0.0), axis=0)
        near = np.min(np.where(nb > 0, nb, np.inf), axis=0)
        t = rng.random((h, w))
        zn = np.where(mixed, near + t * (far - near), zn)
        bad |= drop
        # grazing surfaces
        cos = _normals_cos(z.astype(np.float32), fx, fy, cx, cy)
        bad |= valid & (cos < np.cos(np.deg2rad(model.grazing_deg)))
        # dark surfaces
        if rgb is not None:
            grey = np.asarray(rgb, dtype=np.float32).mean(axis=-1)
            bad |= grey < model.dark_level
        # random dropouts in small blobs
        if model.dropout > 0:
            seeds = rng.random((h, w)) < model.dropout * s / 5.0
            bad |= cv2.dilate(seeds.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & \
                (rng.random((h, w)) < 0.6)
    zn = np.where(bad, 0.0, zn)
    zn = np.round(zn / model.depth_unit) * model.depth_unit
    # depth-to-colour registration: a whole-pixel shift (nearest: no invented depths)
    if model.registration_px > 0 and s > 0:
        dx, dy = (int(v) for v in np.round(rng.normal(0.0, model.registration_px * s, 2)))
        if dx or dy:
            M = np.array([[1, 0, dx], [0, 1, dy]], np.float32)
            zn = cv2.warpAffine(zn.astype(np.float32), M, (w, h), flags=cv2.INTER_NEAREST,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return zn.astype(np.float32)


@dataclass(frozen=True)
class D435iColor:
    """Colour-imager effects: ``exposure`` global gain range, ``white_balance`` per-channel
    gain spread, ``vignetting`` (relative fall-off at the image corners), ``blur_sigma``
    (px range), ``shot_noise`` (σ² = shot · I, I in 0–255) and ``read_noise`` (σ, 0–255),
    ``jpeg_quality`` range (0: no compression); ``scale`` multiplies the noise figures."""

    exposure: tuple[float, float] = (0.82, 1.18)
    white_balance: float = 0.06
    vignetting: float = 0.18
    blur_sigma: tuple[float, float] = (0.3, 0.8)
    shot_noise: float = 0.35
    read_noise: float = 1.5
    jpeg_quality: tuple[int, int] = (75, 95)
    scale: float = 1.0


def d435i_color(rgb: np.ndarray, rng: np.random.Generator, model: D435iColor = D435iColor()) -> np.ndarray:
    """The colour imager's version of an ideal render ``rgb`` (H×W×3 uint8)."""
    img = np.asarray(rgb, dtype=np.float32)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValidationError(f"rgb must be H×W×3, got shape {img.shape}", field="rgb")
    h, w = img.shape[:2]
    gain = rng.uniform(*model.exposure) * (1.0 + rng.uniform(-model.white_balance, model.white_balance, 3))
    img = img * gain[None, None, :].astype(np.float32)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (h / 2)) ** 2
    img *= (1.0 - model.vignetting * r2 / 2.0)[..., None]
    sigma = rng.uniform(*model.blur_sigma)
    if sigma > 0:
        img = np.asarray(cv2.GaussianBlur(img, (0, 0), sigmaX=sigma), np.float32)
    var = model.scale * (model.shot_noise * np.clip(img, 0, None)) + (model.scale * model.read_noise) ** 2
    img = img + rng.standard_normal(img.shape).astype(np.float32) * np.sqrt(var)
    out: np.ndarray = np.clip(np.round(img), 0, 255).astype(np.uint8)
    q = int(rng.integers(model.jpeg_quality[0], model.jpeg_quality[1] + 1)) if model.jpeg_quality[1] > 0 else 0
    if q > 0:
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(out, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, q])
        decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
        if decoded is not None:
            out = cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)
    return out

"""Every range of the synthetic-data generator in one frozen dataclass.

Geometry ranges of the scene itself (plane gradient and height, number of blocks = target +
base + distractors, plane colour and texture) live in
:class:`~cell.plugins.hardware.pybullet.scene.SceneConfig`, embedded here as ``scene``; the
camera poses are drawn, independently of the task, from ``views``
(:class:`~cell.core.survey.ViewDistribution`). The remaining fields are the image-side domain randomisation: light, background,
partial occluders, colour jitter (moderate: colours are referents), sensor noise and blur.
No geometric image augmentation is done at all (no flips: "left" / "right" are referents).
Units: metres, degrees, pixel intensities in [0, 255] unless said otherwise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from cell.core.errors import ValidationError


def _scene_config_default():  # type: ignore[no-untyped-def]
    from cell.plugins.hardware.pybullet.scene import SceneConfig
    # low drops settle in fewer physics steps (≈ 25 % faster generation); blocks still settle by physics
    return SceneConfig(max_blocks=8, gradient_deg=(0.0, 20.0), plane_height=(0.0, 0.15), drop_height=(0.001, 0.008))


def _views_default():  # type: ignore[no-untyped-def]
    from cell.core.survey import ViewDistribution
    # wider than the survey itself (distance 0.46 / 0.62 m, tilt 12°, no azimuth or roll), so a
    # survey view is well inside what the networks saw
    return ViewDistribution(distance=(0.34, 0.68), tilt_deg=(0.0, 30.0), azimuth_deg=(-45.0, 45.0),
                            roll_deg=(-12.0, 12.0), height=(0.0, 0.15))


@dataclass(frozen=True)
class LightConfig:
    """Light randomisation (PyBullet TinyRenderer Phong model).

    The light direction is sampled as ``elevation_deg`` above the plane of the world x–y axes
    and any azimuth; ``color_jitter``: each RGB channel of the light colour in
    [1 − j, 1]; ``ambient`` / ``diffuse`` / ``specular``: coefficient ranges; ``p_shadow``:
    probability that shadows are cast (costs ≈ 50 % more render time).
    """

    elevation_deg: tuple[float, float] = (35.0, 90.0)
    color_jitter: float = 0.15
    ambient: tuple[float, float] = (0.45, 0.75)
    diffuse: tuple[float, float] = (0.25, 0.6)
    specular: tuple[float, float] = (0.0, 0.15)
    p_shadow: float = 0.0


@dataclass(frozen=True)
class BackgroundConfig:
    """What is seen beyond the support plane: the floor z = 0, composited analytically
    (ray–plane depth, Lambert shading, one of the procedural textures tinted with a random
    colour or a flat colour). ``value_range``: grey level of the base colour; ``tint``: each
    channel multiplied by [1 − x, 1 + x] (kept low so backgrounds do not look like block
    colours); ``p_texture``: probability of a texture; ``texture_scale_m``: size of one
    texture tile on the floor (m)."""

    value_range: tuple[float, float] = (30.0, 220.0)
    tint: float = 0.25
    p_texture: float = 0.6
    texture_scale_m: tuple[float, float] = (0.15, 0.6)


@dataclass(frozen=True)
class OcclusionConfig:
    """Partial occluders: fronto-parallel textured cards floating in front of a block
    (written into rgb, depth and the visible masks consistently). ``p_occluder``: probability
    per image; ``size_frac``: card size relative to the occluded block's box; ``min_visib_keep``:
    a card is rejected if a block would keep less than this fraction of its visible pixels."""

    p_occluder: float = 0.25
    max_occluders: int = 2
    size_frac: tuple[float, float] = (0.3, 0.6)
    min_visib_keep: float = 0.55


@dataclass(frozen=True)
class PhotometricConfig:
    """Moderate colour jitter, sensor noise and blur applied to the rendered RGB.

    ``brightness`` / ``contrast`` / ``saturation``: multiplicative factors in [1 − x, 1 + x];
    ``hue_deg``: hue shift in [−x, x] (small: colour names must stay true); ``noise_std``:
    Gaussian noise σ range (0..255 units); ``p_blur`` and ``blur_sigma``: Gaussian blur
    probability and σ range (pixels); ``plane_tint``: extra per-image multiplicative tint of
    the support plane's pixels (each channel in [1 − x, 1 + x])."""

    brightness: float = 0.12
    contrast: float = 0.12
    saturation: float = 0.12
    hue_deg: float = 4.0
    noise_std: tuple[float, float] = (0.0, 4.0)
    p_blur: float = 0.3
    blur_sigma: tuple[float, float] = (0.3, 0.9)
    plane_tint: float = 0.2


RENDERERS: tuple[str, ...] = ("tinyrenderer", "blender")
"""Renderers of ``cell datagen``: PyBullet's TinyRenderer (default) or Blender's Cycles (photoreal)."""

BLENDER_DEVICES: tuple[str, ...] = ("CPU", "CUDA", "OPTIX", "HIP", "ONEAPI", "METAL")
"""Cycles compute devices (``CPU``, or a GPU backend that Blender's build and the machine support)."""


@dataclass(frozen=True)
class BlenderConfig:
    """The photoreal renderer (``renderer="blender"``): Cycles path tracing of the same scene.

    Cost per image: ``samples`` (paths per pixel), ``denoise`` (Open Image Denoise on the
    result), ``max_bounces`` (light bounces); the resolution is the camera's. ``filter_width``:
    pixel filter width (px). Randomisation, drawn per image from the image's seed: ``sun_strength``
    (W/m², the sun shines from the scene's light direction in the light's colour),
    ``sun_angle_deg`` (its angular diameter: shadow softness), ``area_power`` (W) and
    ``area_size`` (m) of a square area light ``area_height`` (m) above the table, tilted up to
    ``area_tilt_deg`` and offset up to ``area_offset`` (m) sideways, ``ambient`` (world
    background strength, a grey tinted by up to ``ambient_tint``); ``exposure`` (stops). Blocks:
    hue ± ``block_hue_deg``, saturation and value × [1 − x, 1 + x] around the catalogue colour,
    ``block_roughness``, clear-coat weight ``block_coat`` and roughness ``block_coat_roughness``,
    a fraction ``p_plastic`` smoother and without the wood grain.

    ``device`` (``CPU`` or a GPU backend of :data:`BLENDER_DEVICES`) and ``threads`` (Cycles CPU
    threads per worker; 0: the cores shared out between the workers) change how fast, not what,
    is rendered: a rerun may change them.
    """

    samples: int = 16
    denoise: bool = True
    max_bounces: int = 4
    filter_width: float = 1.5
    sun_strength: tuple[float, float] = (0.8, 2.4)
    sun_angle_deg: tuple[float, float] = (0.5, 10.0)
    area_power: tuple[float, float] = (1.0, 8.0)
    area_size: tuple[float, float] = (0.3, 1.0)
    area_height: tuple[float, float] = (0.8, 1.6)
    area_tilt_deg: tuple[float, float] = (0.0, 35.0)
    area_offset: float = 0.6
    ambient: tuple[float, float] = (0.08, 0.3)
    ambient_tint: float = 0.1
    exposure: tuple[float, float] = (-0.3, 0.3)
    block_hue_deg: float = 2.5
    block_saturation: float = 0.06
    block_value: float = 0.08
    block_roughness: tuple[float, float] = (0.3, 0.6)
    block_coat: tuple[float, float] = (0.05, 0.35)
    block_coat_roughness: tuple[float, float] = (0.05, 0.3)
    p_plastic: float = 0.3
    device: str = "CPU"
    threads: int = 0

    def __post_init__(self) -> None:
        if self.samples < 1:
            raise ValidationError("samples must be ≥ 1", field="samples", value=self.samples)
        if self.max_bounces < 0:
            raise ValidationError("max_bounces must be ≥ 0", field="max_bounces", value=self.max_bounces)
        if self.filter_width <= 0:
            raise ValidationError("filter_width must be > 0", field="filter_width", value=self.filter_width)
        if self.threads < 0:
            raise ValidationError("threads must be ≥ 0 (0: automatic)", field="threads", value=self.threads)
        if self.device not in BLENDER_DEVICES:
            raise ValidationError(f"device must be one of {', '.join(BLENDER_DEVICES)}, got {self.device!r}",
                                  field="device", value=self.device)
        if not 0.0 <= self.p_plastic <= 1.0:
            raise ValidationError("p_plastic must be in [0, 1]", field="p_plastic", value=self.p_plastic)


RUNTIME_FIELDS: tuple[tuple[str, str], ...] = (("blender", "device"), ("blender", "threads"))
"""Settings that change the speed, not the content, of a dataset: ignored when a rerun is compared
with the configuration a split was started with."""


@dataclass(frozen=True)
class DatagenConfig:
    """Configuration of ``cell datagen``.

    ``width`` / ``height``: image size (px; intrinsics are the D435i colour camera's, scaled);
    ``shard_size``: images per shard (= one BOP scene folder, written atomically);
    ``jpg_quality``: RGB JPEG quality (0 → store PNG); ``depth_scale_mm``: depth PNG unit in mm
    (0.1 → 0.1 mm steps, up to 6.5 m); ``language_split``: the instruction-template split
    (``train``, ``held_out`` or ``novel``; both dataset splits train / val use ``train`` by default);
    ``views``: where the camera looks from (drawn without the task, see :mod:`cell.core.survey`);
    ``sensor``: ``ideal`` (exact depth, the render's colours) or ``d435i`` (the depth and colour a
    RealSense D435i delivers, :mod:`cell.core.sensor`; annotations stay exact); ``renderer``: the
    images' renderer, ``tinyrenderer`` (PyBullet, default) or ``blender`` (Cycles, photoreal, set
    up by ``blender``; the scenes, poses, annotations and splits are the same for a given seed).
    """

    width: int = 640
    height: int = 480
    shard_size: int = 100
    jpg_quality: int = 92
    depth_scale_mm: float = 0.1
    language_split: str = "train"
    sensor: str = "ideal"
    renderer: str = "tinyrenderer"
    scene: Any = field(default_factory=_scene_config_default)
    views: Any = field(default_factory=_views_default)
    light: LightConfig = LightConfig()
    background: BackgroundConfig = BackgroundConfig()
    occlusion: OcclusionConfig = OcclusionConfig()
    photometric: PhotometricConfig = PhotometricConfig()
    blender: BlenderConfig = BlenderConfig()

    def __post_init__(self) -> None:
        if self.width < 32 or self.height < 32:
            raise ValidationError("image must be at least 32×32", field="width")
        if self.shard_size < 1:
            raise ValidationError("shard_size must be ≥ 1", field="shard_size", value=self.shard_size)
        if not 0 <= self.jpg_quality <= 100:
            raise ValidationError("jpg_quality must be in [0, 100]", field="jpg_quality")
        if self.depth_scale_mm <= 0:
            raise ValidationError("depth_scale_mm must be > 0", field="depth_scale_mm")
        from cell.core.sensor import SENSORS
        if self.sensor not in SENSORS:
            raise ValidationError(f"sensor must be one of {', '.join(SENSORS)}, got {self.sensor!r}", field="sensor",
                                  value=self.sensor)
        if self.renderer not in RENDERERS:
            raise ValidationError(f"renderer must be one of {', '.join(RENDERERS)}, got {self.renderer!r}",
                                  field="renderer", value=self.renderer)
        from cell.core.language.templates import SPLITS
        if self.language_split not in SPLITS:
            raise ValidationError(f"language_split must be one of {', '.join(repr(s) for s in SPLITS)}, "
                                  f"got {self.language_split!r}", field="language_split", value=self.language_split)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able nested dict (tuples become lists)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "DatagenConfig":
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        from cell.core.survey import ViewDistribution
        from cell.plugins.hardware.pybullet.scene import SceneConfig

        def build(klass, values):  # type: ignore[no-untyped-def]
            names = {f.name: f for f in dataclasses.fields(klass)}
            unknown = set(values) - set(names)
            if unknown:
                raise ValidationError(f"unknown {klass.__name__} keys: {sorted(unknown)}")
            kw = {}
            for k, v in values.items():
                kw[k] = tuple(v) if isinstance(v, list) else v
            return klass(**kw)

        d = dict(d)
        sub = {"scene": SceneConfig, "views": ViewDistribution, "light": LightConfig, "background": BackgroundConfig,
               "occlusion": OcclusionConfig, "photometric": PhotometricConfig, "blender": BlenderConfig}
        for k, klass in sub.items():
            if k in d:
                d[k] = build(klass, d[k])
        return build(cls, d)

    def identity(self) -> dict[str, Any]:
        """:meth:`to_dict` without :data:`RUNTIME_FIELDS`: what a resumed split must match."""
        d = self.to_dict()
        for section, key in RUNTIME_FIELDS:
            d.get(section, {}).pop(key, None)
        return d

"""Render one image with Cycles and read its passes back as arrays: the colour (linear, then
encoded to 8-bit sRGB), the depth along the camera's optical axis (m) and the object index.

Cycles' Depth pass of a perspective camera is the distance along the optical axis (planar z, as
OpenCV and the TinyRenderer path have it), not along the ray: :func:`depth_from_z_pass` only
clips it to the camera's range (tested against the TinyRenderer's depth of the same scene).
The passes go through the compositor's File Output node as 32-bit OpenEXR files in a temporary
folder and are loaded back through bpy (no EXR reader needed besides Blender's).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from typing import Any

import numpy as np
import structlog

from cell.core.datagen.errors import DatagenError
from cell.plugins.hardware.pybullet.datagen.blender.runtime import captured_output
from cell.plugins.hardware.pybullet.datagen.config import BlenderConfig

log = structlog.get_logger(__name__)

PASSES = ("rgb", "depth", "index")


@dataclass(frozen=True)
class PhotoShot:
    """A photoreal render: ``rgb`` H×W×3 uint8 sRGB, ``depth`` H×W float32 m along the camera
    axis (0 = nothing within the camera's range), ``index`` H×W int32 object-index pass (block
    ids, :data:`~.scene.PLANE_INDEX`, :data:`~.scene.FLOOR_INDEX`, 0 = nothing), ``seconds``
    the render time."""

    rgb: np.ndarray
    depth: np.ndarray
    index: np.ndarray
    seconds: float


def configure_cycles(bpy: Any, scene: Any, cfg: BlenderConfig, *, threads: int, seed: int) -> None:
    """Cycles settings of ``cfg`` (samples, denoiser, bounces, pixel filter, device) with
    ``threads`` CPU threads (0: Blender's automatic count) and the noise ``seed``."""
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.samples = int(cfg.samples)
    c.use_adaptive_sampling = False
    c.seed = int(seed) % (2**31 - 1)
    c.use_animated_seed = False
    c.max_bounces = int(cfg.max_bounces)
    c.diffuse_bounces = min(int(cfg.max_bounces), 4)
    c.glossy_bounces = min(int(cfg.max_bounces), 4)
    c.transmission_bounces = 0
    c.volume_bounces = 0
    c.transparent_max_bounces = 2
    c.caustics_reflective = False
    c.caustics_refractive = False
    c.filter_width = float(cfg.filter_width)
    c.use_denoising = bool(cfg.denoise)
    if cfg.denoise:  # one OIDN pass on colour + albedo + normal (the albedo and normal are not prefiltered)
        c.denoiser = "OPENIMAGEDENOISE"
        c.denoising_input_passes = "RGB_ALBEDO_NORMAL"
        c.denoising_prefilter = "FAST"
        c.denoising_quality = "BALANCED"
    scene.render.threads_mode = "FIXED" if threads > 0 else "AUTO"
    if threads > 0:
        scene.render.threads = int(threads)
    scene.render.use_persistent_data = False
    scene.render.film_transparent = False
    _select_device(bpy, scene, cfg.device)
    vl = scene.view_layers[0]
    vl.use_pass_combined = True
    vl.use_pass_z = True
    vl.use_pass_object_index = True


def _select_device(bpy: Any, scene: Any, device: str) -> None:
    if device == "CPU":
        scene.cycles.device = "CPU"
        return
    prefs = bpy.context.preferences.addons["cycles"].preferences
    try:
        prefs.compute_device_type = device
    except TypeError as exc:
        raise DatagenError(f"this Blender build cannot use {device} for Cycles; use --blender-device CPU") from exc
    if hasattr(prefs, "refresh_devices"):
        prefs.refresh_devices()
    else:
        prefs.get_devices()
    used = 0
    for d in prefs.devices:
        d.use = d.type == device
        used += int(d.use)
    if not used:
        raise DatagenError(f"Cycles found no {device} device on this machine; use --blender-device CPU")
    scene.cycles.device = "GPU"


def _add_file_outputs(bpy: Any, scene: Any, folder: str) -> None:
    tree = bpy.data.node_groups.new("passes", "CompositorNodeTree")
    scene.compositing_node_group = tree
    layers = tree.nodes.new("CompositorNodeRLayers")
    out = tree.nodes.new("CompositorNodeOutputFile")
    out.directory = folder + os.sep
    out.file_name = "pass_"
    out.format.media_type = "IMAGE"
    out.format.file_format = "OPEN_EXR"
    out.format.color_depth = "32"
    out.format.exr_codec = "NONE"
    for name, kind, src in (("rgb", "RGBA", "Image"), ("depth", "FLOAT", "Depth"), ("index", "FLOAT", "Object Index")):
        out.file_output_items.new(kind, name)
        tree.links.new(layers.outputs[src], out.inputs[name])
    scene.render.use_compositing = True


def _read_exr(bpy: Any, path: str, channels: int) -> np.ndarray:
    img = bpy.data.images.load(path, check_existing=False)
    try:
        img.colorspace_settings.is_data = True
        w, h = int(img.size[0]), int(img.size[1])
        c = int(img.channels)
        px = np.empty(w * h * c, dtype=np.float32)
        img.pixels.foreach_get(px)
    finally:
        bpy.data.images.remove(img)
    return px.reshape(h, w, c)[::-1, :, :channels].copy()  # Blender's rows run bottom-up


def encode_srgb(linear: np.ndarray, exposure_stops: float = 0.0) -> np.ndarray:
    """8-bit sRGB of linear colours (Blender's "Standard" view transform), after an exposure."""
    x = np.clip(np.asarray(linear, dtype=np.float64) * (2.0 ** float(exposure_stops)), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    out: np.ndarray = np.round(s * 255.0).astype(np.uint8)
    return out


def depth_from_z_pass(z: np.ndarray, near: float, far: float) -> np.ndarray:
    """Depth (float32 m, 0 = none) from Cycles' Depth pass: values outside [near, far] (the
    background is 10¹⁰) become 0."""
    d = np.asarray(z, dtype=np.float32)
    return np.where(np.isfinite(d) & (d >= near) & (d <= far), d, np.float32(0.0)).astype(np.float32)


def render_passes(bpy: Any, scene: Any, *, near: float, far: float, exposure_stops: float) -> PhotoShot:
    """Render ``scene`` (camera, objects and Cycles already set up) and return its passes."""
    import time
    with tempfile.TemporaryDirectory(prefix="cell-blender-") as folder:
        _add_file_outputs(bpy, scene, folder)
        t0 = time.perf_counter()
        with captured_output() as lines:
            bpy.ops.render.render(write_still=False)
        seconds = time.perf_counter() - t0
        missing = [p for p in PASSES if not os.path.exists(os.path.join(folder, f"pass_{p}.exr"))]
        if missing:
            raise DatagenError(f"Blender rendered no {', '.join(missing)} pass; its log ends: "
                               f"{' | '.join(lines[-5:])}")
        rgb = _read_exr(bpy, os.path.join(folder, "pass_rgb.exr"), 3)
        z = _read_exr(bpy, os.path.join(folder, "pass_depth.exr"), 1)[..., 0]
        index = _read_exr(bpy, os.path.join(folder, "pass_index.exr"), 1)[..., 0]
    log.debug("blender render", seconds=round(seconds, 3), log_lines=len(lines))
    return PhotoShot(rgb=encode_srgb(rgb, exposure_stops), depth=depth_from_z_pass(z, near, far),
                     index=np.rint(index).astype(np.int32), seconds=seconds)

"""One photoreal image: an empty Blender scene, Cycles set up, the scene's objects, materials
and lights drawn from the image's generator, rendered and read back."""

from __future__ import annotations

import numpy as np
import structlog

from cell.plugins.hardware.pybullet.datagen.blender.build import build_photo_scene
from cell.plugins.hardware.pybullet.datagen.blender.passes import PhotoShot, configure_cycles, render_passes
from cell.plugins.hardware.pybullet.datagen.blender.runtime import captured_output, fresh_scene, load_bpy
from cell.plugins.hardware.pybullet.datagen.blender.scene import PhotoScene
from cell.plugins.hardware.pybullet.datagen.config import BlenderConfig

log = structlog.get_logger(__name__)


class BlenderRenderer:
    """Renders :class:`PhotoScene` s with Cycles (imports bpy on construction: raises
    :class:`~.runtime.MissingBlenderError` without it). ``threads``: Cycles CPU threads (0:
    Blender's automatic count)."""

    def __init__(self, cfg: BlenderConfig, *, threads: int | None = None) -> None:
        self.cfg = cfg
        self.threads = int(cfg.threads if threads is None else threads)
        self.bpy = load_bpy()

    def render(self, photo: PhotoScene, rng: np.random.Generator) -> PhotoShot:
        """Render ``photo``; every random choice (noise seed, materials, lights, exposure) is
        drawn from ``rng``, so the same generator state gives the same image."""
        bpy, cfg = self.bpy, self.cfg
        scene = fresh_scene(bpy)
        with captured_output() as lines:  # Cycles reports the GPU libraries it did not find
            configure_cycles(bpy, scene, cfg, threads=self.threads, seed=int(rng.integers(2**31 - 1)))
        if lines:
            log.debug("cycles set-up messages", lines=lines[-5:])
        build_photo_scene(bpy, scene, photo, rng, cfg)
        exposure = float(rng.uniform(*cfg.exposure))
        shot = render_passes(bpy, scene, near=photo.near, far=photo.far, exposure_stops=exposure)
        log.debug("photoreal image", blocks=len(photo.blocks), seconds=round(shot.seconds, 2),
                  samples=cfg.samples, denoise=cfg.denoise)
        return shot

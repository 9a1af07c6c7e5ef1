"""Rendering one annotated image, writing shards atomically, and running many workers.

Determinism: image ``index`` of a dataset with seed ``S`` uses the scene seed
:func:`image_seed` (S, index) and a domain-randomisation generator seeded with
(S, index); every shard is rendered by a fresh :class:`PyBulletWorld`, so a shard's content
does not depend on which worker renders it or on what that worker rendered before — the
worker count never changes the result.

Resumability: a shard is written into ``<split>/.tmp-<scene>-<pid>/`` and renamed to
``<split>/<scene>/`` when complete (an atomic rename on one file system); a rerun skips the
finished scene folders and removes stale temporary ones.

Renderers: the scene, the camera pose, the domain randomisation and every annotation come from
the simulator's TinyRenderer pass whatever the renderer; ``renderer="blender"`` then re-shoots
the same scene with Cycles (:mod:`.blender`) and only the rgb and depth images change.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import shutil
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, TextIO

import numpy as np
import structlog

from cell.core.datagen import bop, bop_params, coco
from cell.core.datagen.annotate import InstanceGT, instance_gt
from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig, RUNTIME_FIELDS
from cell.core.datagen.errors import DatagenError, describe_os_error
from cell.core.errors import CellError
from cell.plugins.hardware.pybullet.datagen.randomize import (add_occluders, composite_background, photometric, sample_lighting,
                                         tint_region)
from cell.core.geometry import invert

log = structlog.get_logger(__name__)

EST_BYTES_PER_IMAGE = 260_000
"""Rough size of one image on disk (rgb + depth + masks + json), for the free-space check."""
MAX_SCENE_TRIES = 8


def image_seed(seed: int, index: int) -> int:
    """Scene seed (62-bit) of image ``index`` of a dataset with seed ``seed``."""
    a, b = np.random.SeedSequence([int(seed), int(index), 0x5CE]).generate_state(2, np.uint32)
    return int((int(a) << 30) ^ int(b))


def intrinsics_for(cfg: DatagenConfig):  # type: ignore[no-untyped-def]
    """The D435i colour intrinsics scaled to ``cfg.width`` × ``cfg.height``."""
    from cell.core.data import CameraIntrinsics
    from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480 as K0
    sx, sy = cfg.width / K0.width, cfg.height / K0.height
    return CameraIntrinsics(K0.fx * sx, K0.fy * sy, K0.cx * sx, K0.cy * sy, cfg.width, cfg.height)


@dataclass
class ImageSample:
    """One generated image in memory: ``rgb`` H×W×3 uint8, ``depth`` H×W float32 m, the
    instances in ``scene_gt`` order, the task, ``K``, the camera pose ``T_world_cam`` and the
    assembly pose ``T_cam_assembly`` (4×4 m), the base ``face`` of side actions, the scene seed."""

    rgb: np.ndarray
    depth: np.ndarray
    instances: list[InstanceGT]
    task: Any
    K: np.ndarray
    T_world_cam: np.ndarray
    T_cam_assembly: np.ndarray
    face: str | None
    seed: int
    n_occluders: int


class ImageGenerator:
    """Owns one PyBullet world (and, for ``renderer="blender"``, a Blender renderer) and renders
    annotated images from (dataset seed, index). After :meth:`generate`, ``last_reference`` holds
    the simulator pass the annotations were made from (rgb before colour jitter, depth, segmentation;
    occluder cards included) and ``last_photo`` the Blender render (None for the TinyRenderer)."""

    def __init__(self, cfg: DatagenConfig) -> None:
        import pybullet as p

        from cell.plugins.hardware.pybullet.world import PyBulletWorld
        self.cfg = cfg
        self.intrinsics = intrinsics_for(cfg)
        self.K = self.intrinsics.K
        self.world = PyBulletWorld(intrinsics=self.intrinsics, scene_config=cfg.scene, views=cfg.views)
        # The floor is composited analytically (randomised, half the render time saved);
        # invisible bodies are skipped by the TinyRenderer. Physics is unchanged.
        p.changeVisualShape(self.world.floor, -1, rgbaColor=[1, 1, 1, 0], physicsClientId=self.world.client)
        self.photo: Any = None
        if cfg.renderer == "blender":
            from cell.plugins.hardware.pybullet.datagen.blender.renderer import BlenderRenderer
            self.photo = BlenderRenderer(cfg.blender)
        self.last_reference: Any = None
        self.last_photo: Any = None

    def close(self) -> None:
        """Disconnect the world."""
        self.world.close()

    def generate(self, dataset_seed: int, index: int) -> ImageSample:
        """Render and annotate image ``index`` (deterministic given the world's history)."""
        from cell.core.errors import CellError
        cfg = self.cfg
        rng = np.random.default_rng([int(dataset_seed), int(index), 0xD6])
        w = self.world
        w.lighting = sample_lighting(rng, cfg.light)
        base_seed = image_seed(dataset_seed, index)
        for k in range(MAX_SCENE_TRIES):
            seed = base_seed + k * 7919
            try:
                st = w.reset(seed, split=cfg.language_split, view_rng=rng)
                break
            except CellError as exc:  # DriverFault: no valid layout for this seed
                log.debug("scene seed rejected", seed=seed, error=str(exc))
        else:
            raise DatagenError(f"no valid scene for image {index} after {MAX_SCENE_TRIES} seeds")
        rgbd, scene = w.last_render, w.scene
        if rgbd is None or scene is None:  # reset() builds a scene and renders it, or raises
            raise RuntimeError(f"image {index}: the world was reset without a scene or a render")
        T_world_cam = np.asarray(w.last_render_pose)
        rgb = rgbd.rgb.copy()
        depth = rgbd.depth.copy()
        seg = rgbd.segmentation.copy()
        composite_background(rgb, depth, seg, self.K, T_world_cam, w.lighting, rng, cfg.background)
        tint_region(rgb, seg == scene.plane_body, rng, cfg.photometric.plane_tint)
        bodies = [scene.bodies[b.id] for b in scene.spec.blocks]
        occ = add_occluders(rgb, depth, seg, bodies, rng, cfg.occlusion)
        from cell.plugins.hardware.pybullet.camera import RGBD
        self.last_reference = RGBD(rgb=rgb, depth=depth, segmentation=seg)
        out_rgb, out_depth = rgb, depth
        if self.photo is not None:
            out_rgb, out_depth = self._photoreal(dataset_seed, index, T_world_cam, occ)
        out_rgb = photometric(out_rgb, rng, cfg.photometric)
        T_cam_world = invert(T_world_cam)
        # annotations from the simulator pass, whatever the renderer (the same geometry and camera)
        instances = [instance_gt(b.id, b.type, b.color, T_cam_world @ scene.T_world_block(w.client, b.id), seg, depth,
                                 scene.bodies[b.id], self.K) for b in scene.spec.blocks]
        if cfg.sensor == "d435i":  # what the camera delivers; the annotations stay exact
            from cell.core.sensor import d435i_color, d435i_depth
            srng = np.random.default_rng([int(dataset_seed), int(index), 0x435])
            out_depth = d435i_depth(out_depth, srng, (self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]),
                                    rgb=out_rgb)
            out_rgb = d435i_color(out_rgb, srng)
        T_cam_asm = T_cam_world @ st.T_world_assembly
        return ImageSample(rgb=out_rgb, depth=out_depth, instances=instances, task=st.task, K=self.K,
                           T_world_cam=T_world_cam, T_cam_assembly=T_cam_asm, face=st.face, seed=seed,
                           n_occluders=len(occ))

    def _photoreal(self, dataset_seed: int, index: int, T_world_cam: np.ndarray,
                   occluders: list) -> tuple[np.ndarray, np.ndarray]:
        """Cycles' rgb and depth of the current scene, with the simulator pass's occluder cards
        pasted in (their pixels and depths, as the annotations have them). The render's own
        randomisation has its own stream, so the shared one is drawn exactly as without it."""
        from cell.plugins.hardware.pybullet.datagen.blender.scene import photo_scene_from_world
        prng = np.random.default_rng([int(dataset_seed), int(index), 0xB1E])
        shot = self.photo.render(photo_scene_from_world(self.world, T_world_cam), prng)
        self.last_photo = shot
        ref = self.last_reference
        rgb, depth = shot.rgb.copy(), shot.depth.copy()
        for o in occluders:
            rgb[o.mask] = ref.rgb[o.mask]
            depth[o.mask] = ref.depth[o.mask]
        return rgb, depth


def _count(sample: ImageSample, c: dict[str, Counter]) -> None:
    t = sample.task
    by_id = {i.block_id: i for i in sample.instances}
    c["action"][t.action] += 1
    c["target_type"][by_id[t.target_id].type] += 1
    c["base_type"][by_id[t.base_id].type] += 1
    c["template"][t.template_id or "?"] += 1
    for i in sample.instances:
        c["block_type"][i.type] += 1
        c["color"][i.color] += 1
    c["blocks_per_image"][str(len(sample.instances))] += 1
    c["occluded_images"]["yes" if sample.n_occluders else "no"] += 1


SUMMARY_KEYS = ("block_type", "color", "action", "target_type", "base_type", "template", "blocks_per_image",
                "occluded_images")


def write_sample(d: Path, im_id: int, sample: ImageSample, cfg: DatagenConfig) -> None:
    """Write the rgb, depth and visible-mask files of one image into scene folder ``d``."""
    ext = "jpg" if cfg.jpg_quality > 0 else "png"
    bop.write_rgb(d / "rgb" / bop.rgb_name(im_id, ext), sample.rgb, cfg.jpg_quality)
    bop.write_png(d / "depth" / f"{im_id:06d}.png", bop.encode_depth(sample.depth, cfg.depth_scale_mm))
    for gt_id, inst in enumerate(sample.instances):
        bop.write_png(d / "mask_visib" / bop.mask_name(im_id, gt_id), inst.mask_visib.astype(np.uint8) * 255, level=1)


def render_shard(root: Path, split: str, shard: int, n_images: int, dataset_seed: int, cfg: DatagenConfig,
                 tick: Callable[[], None] | None = None) -> dict[str, dict[str, int]]:
    """Render shard ``shard`` (images shard·shard_size … + n_images − 1) of ``split`` with a
    fresh world into a temporary folder, then rename it into place. Returns its counts."""
    split_dir = root / split
    final = split_dir / bop.scene_name(shard)
    if final.exists():  # finished by an earlier attempt (a retried task): nothing to redo
        return bop.read_json(final / "shard_summary.json")["counts"]
    tmp = split_dir / f".tmp-{bop.scene_name(shard)}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    for sub in ("rgb", "depth", "mask_visib"):
        (tmp / sub).mkdir(parents=True)
    gen = ImageGenerator(cfg)
    counts: dict[str, Counter] = {k: Counter() for k in SUMMARY_KEYS}
    cams: dict[str, Any] = {}
    gts: dict[str, Any] = {}
    infos: dict[str, Any] = {}
    images: list[dict[str, Any]] = []
    anns: list[dict[str, Any]] = []
    ext = "jpg" if cfg.jpg_quality > 0 else "png"
    try:
        for im_id in range(n_images):
            index = shard * cfg.shard_size + im_id
            s = gen.generate(dataset_seed, index)
            write_sample(tmp, im_id, s, cfg)
            key = str(im_id)
            cams[key] = bop.scene_camera_entry(s.K, s.T_world_cam, cfg.depth_scale_mm)
            gts[key] = [bop.gt_entry(i.obj_id, i.T_cam_block) for i in s.instances]
            infos[key] = [{"bbox_obj": i.bbox_obj, "bbox_visib": i.bbox_visib, "px_count_all": i.px_count_all,
                           "px_count_valid": i.px_count_valid, "px_count_visib": i.px_count_visib,
                           "visib_fract": i.visib_fract} for i in s.instances]
            by_id = {i.block_id: i for i in s.instances}
            fname = f"{split}/{bop.scene_name(shard)}/rgb/{bop.rgb_name(im_id, ext)}"
            images.append(coco.image_record(index, fname, cfg.width, cfg.height, s.task, shard, im_id, s.K,
                                            by_id[s.task.target_id].T_cam_block, by_id[s.task.base_id].T_cam_block,
                                            s.T_cam_assembly, s.face, s.seed))
            anns += coco.annotation_records(index, s.task, s.instances)
            _count(s, counts)
            if tick is not None:
                tick()
    finally:
        gen.close()
    bop.write_json(tmp / "scene_camera.json", cams)
    bop.write_json(tmp / "scene_gt.json", gts)
    bop.write_json(tmp / "scene_gt_info.json", infos)
    bop.write_json(tmp / "scene_grounding.json", {"images": images, "annotations": anns})
    summary = {k: dict(sorted(v.items())) for k, v in counts.items()}
    bop.write_json(tmp / "shard_summary.json", {"images": n_images, "counts": summary})
    try:
        os.rename(tmp, final)
    except OSError:
        if not final.exists():
            raise
        shutil.rmtree(tmp, ignore_errors=True)  # another attempt won the race; keep its copy
    return summary


# --- the multi-process driver ------------------------------------------------------------------

_TICKS: Any = None


def _init_worker(q: Any, logging_settings: dict | None = None) -> None:
    global _TICKS
    _TICKS = q
    if logging_settings:  # a worker from the fork server logs as the parent was told to
        from cell.core.logs import configure_logging
        configure_logging(**logging_settings)  # type: ignore[arg-type]


def _tick() -> None:
    if _TICKS is not None:
        _TICKS.put(1)


def _shard_job(args: tuple) -> tuple[int, dict]:
    root, split, shard, n, seed, cfg_dict = args
    cfg = DatagenConfig.from_dict(cfg_dict)
    return shard, render_shard(Path(root), split, shard, n, seed, cfg, tick=_tick)


def _shard_job_plain(args: tuple) -> tuple[int, dict]:
    root, split, shard, n, seed, cfg_dict = args
    cfg = DatagenConfig.from_dict(cfg_dict)
    return shard, render_shard(Path(root), split, shard, n, seed, cfg)


@dataclass(frozen=True)
class GenerationReport:
    """What a ``cell datagen`` run did: images in the split, images rendered now, shards
    skipped because they were finished, seconds, and the counts of the whole split."""

    root: Path
    split: str
    images: int
    rendered: int
    skipped_shards: int
    seconds: float
    counts: dict[str, dict[str, int]]

    @property
    def images_per_s(self) -> float:
        return self.rendered / self.seconds if self.seconds > 0 else 0.0


def _prepare_root(root: Path, split: str, images: int, seed: int, cfg: DatagenConfig, force: bool) -> None:
    if root.exists() and not root.is_dir():
        raise DatagenError(f"--out {root} exists and is not a folder")
    meta_path = root / bop.DATASET_FILE
    if root.is_dir() and any(root.iterdir()) and not meta_path.exists() and not force:
        raise DatagenError(f"--out {root} exists, is not empty and is not a cell dataset (no {bop.DATASET_FILE}); "
                           f"use --force to write into it anyway")
    try:
        root.mkdir(parents=True, exist_ok=True)
        if not os.access(root, os.W_OK):
            raise PermissionError(13, "Permission denied", str(root))
        meta: dict[str, Any] = bop.read_json(meta_path) if meta_path.exists() else {"format": bop.FORMAT, "splits": {}}
        if meta.get("format") != bop.FORMAT:
            raise DatagenError(f"{meta_path} has format {meta.get('format')!r}, expected {bop.FORMAT!r}")
        want = bop.read_json_roundtrip({"seed": int(seed), "images": int(images), "config": cfg.to_dict()})
        have = meta["splits"].get(split)
        if have is not None:
            for k in ("seed", "images", "config"):
                same = _same_config(have.get(k), cfg) if k == "config" else have.get(k) == want[k]
                if not same:
                    raise DatagenError(f"split {split!r} of {root} was generated with a different {k} "
                                       f"({have.get(k) if k != 'config' else '…'}); use another --out or split")
        else:
            other = [s for s, v in meta["splits"].items() if v.get("seed") == int(seed)]
            if other:
                log.warning("same seed as another split: the images would repeat", split=split, other=other)
            meta["splits"][split] = {**want, "complete": False}
            bop.write_json(meta_path, meta, indent=1)
        K = intrinsics_for(cfg).K
        bop.write_json(root / "camera.json", bop.camera_json(K, cfg.width, cfg.height, cfg.depth_scale_mm), indent=1)
        if not (root / "models_eval" / "models_info.json").exists():
            from cell.core.blocks.models_info import write_bop_models
            write_bop_models(root / "models")
        (root / split).mkdir(exist_ok=True)
    except OSError as exc:
        raise describe_os_error(exc, str(root)) from exc


def _same_config(stored: Any, cfg: DatagenConfig) -> bool:
    """Whether the configuration stored for a split (``dataset.json``) is ``cfg``, apart from the
    :data:`RUNTIME_FIELDS` (a split written before a field existed reads as that field's default)."""
    if not isinstance(stored, dict):
        return False
    d = bop.read_json_roundtrip(stored)
    for section, key in RUNTIME_FIELDS:
        if isinstance(d.get(section), dict):
            d[section].pop(key, None)
    try:
        have = DatagenConfig.from_dict(d).identity()
    except (CellError, TypeError, ValueError):
        return False
    return bop.read_json_roundtrip(have) == bop.read_json_roundtrip(cfg.identity())


def _runtime_config(cfg: DatagenConfig, workers: int) -> DatagenConfig:
    """``cfg`` with the automatic Cycles thread count resolved: the cores shared out between the workers."""
    if cfg.renderer != "blender" or cfg.blender.threads > 0:
        return cfg
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return dataclasses.replace(cfg, blender=dataclasses.replace(cfg.blender, threads=max(1, cores // max(1, workers))))


def _check_space(root: Path, n_images: int) -> None:
    need = n_images * EST_BYTES_PER_IMAGE
    free = shutil.disk_usage(root).free
    if free < need:
        raise DatagenError(f"not enough disk space in {root}: about {need / 1e6:.0f} MB needed for {n_images} "
                           f"images, {free / 1e6:.0f} MB free")


def generate_dataset(out: str | Path, *, images: int, split: str, seed: int, workers: int = 1,
                     config: DatagenConfig = DatagenConfig(), force: bool = False, progress: bool = True,
                     stream: TextIO | None = None, executor: str = "local",
                     address: str | None = None) -> GenerationReport:
    """Render ``images`` annotated images of ``split`` into dataset folder ``out`` with
    ``workers`` processes, or one Ray task per shard with ``executor="ray"`` (on the cluster
    at ``address``, or a local Ray with ``workers`` CPUs). See the module docstring for
    determinism and resumption; the output folder must be shared storage on a cluster."""
    if executor not in ("local", "ray"):
        raise DatagenError(f"unknown executor {executor!r} (local or ray)")
    if images < 1:
        raise DatagenError("--images must be ≥ 1")
    if workers < 1:
        raise DatagenError("--workers must be ≥ 1")
    if not split or "/" in split or split.startswith("."):
        raise DatagenError(f"bad split name {split!r}")
    if config.renderer == "blender":  # before anything is written: the install command when bpy is missing
        from cell.plugins.hardware.pybullet.datagen.blender.runtime import require_bpy
        require_bpy()
    folder = bop_params.split_folder(split, physically_based=config.renderer == "blender")
    if folder != split:
        log.info("a physically-based training split is written as BOP names it", split=split, folder=folder)
        split = folder
    root = Path(out)
    _prepare_root(root, split, images, seed, config, force)
    run_cfg = _runtime_config(config, workers)
    split_dir = root / split
    for stale in split_dir.glob(".tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)
    size = config.shard_size
    n_shards = (images + size - 1) // size
    done = {p.name for p in bop.split_scenes(root, split)}
    jobs = []
    for s in range(n_shards):
        if bop.scene_name(s) in done:
            continue
        jobs.append((str(root), split, s, min(size, images - s * size), int(seed), run_cfg.to_dict()))
    todo_images = sum(j[3] for j in jobs)
    if todo_images:
        _check_space(root, todo_images)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=todo_images, unit="img", desc=f"datagen {split}", file=stream, dynamic_ncols=True)
    try:
        if executor == "ray" and jobs:
            from cell.core.distributed.ray_exec import run_on_ray
            run_on_ray(_shard_job_plain, jobs, address=address, num_cpus=workers,
                       on_result=lambda i, _r: bar.update(jobs[i][3]) if bar is not None else None)
        elif len(jobs) <= 1:
            for j in jobs:
                render_shard(Path(j[0]), j[1], j[2], j[3], j[4], run_cfg, tick=(bar.update if bar else None))
        elif jobs:
            _run_pool(jobs, workers, bar)
    except OSError as exc:
        raise describe_os_error(exc, str(split_dir)) from exc
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    for stale in split_dir.glob(".tmp-*"):  # left by a worker that died mid-shard
        shutil.rmtree(stale, ignore_errors=True)
    try:
        report = finalize_split(root, split, images)
    except OSError as exc:
        raise describe_os_error(exc, str(root)) from exc
    return GenerationReport(root=root, split=split, images=images, rendered=todo_images,
                            skipped_shards=n_shards - len(jobs), seconds=seconds, counts=report)


def _run_pool(jobs: list[tuple], workers: int, bar: Any) -> None:
    # workers start from a fork server, not by forking this process: the pool forks a new worker
    # per shard from its own handler thread, and a fork taken while other threads hold locks (the
    # pool's, an imported library's thread pool) can leave the child stuck before it runs
    ctx: Any
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
    else:
        ctx = mp.get_context("spawn")
    q = ctx.Queue()
    # one process per shard: PyBullet does not return the memory of removed bodies / closed
    # clients to the OS (≈ 1–2 MB per image), so long-lived workers would grow without bound
    from cell.core.logs import current_logging

    with ctx.Pool(processes=min(workers, len(jobs)), initializer=_init_worker, initargs=(q, current_logging()),
                  maxtasksperchild=1) as pool:
        res = pool.map_async(_shard_job, jobs, chunksize=1)
        while True:
            try:
                while True:
                    q.get(timeout=0.2)
                    if bar is not None:
                        bar.update(1)
            except Exception:  # queue.Empty
                pass
            if res.ready():
                break
        res.get()  # re-raise a worker's error
        while not q.empty():
            q.get()
            if bar is not None:
                bar.update(1)


def finalize_split(root: Path, split: str, images: int) -> dict[str, dict[str, int]]:
    """Merge the shards' grounding files into ``grounding_<split>.json``, sum their counts and
    mark the split complete in ``dataset.json`` when all shards exist."""
    scenes = bop.split_scenes(root, split)
    merged = coco.merge([s / "scene_grounding.json" for s in scenes], split)
    bop.write_json(root / f"grounding_{split}.json", merged)
    total: dict[str, Counter] = {k: Counter() for k in SUMMARY_KEYS}
    n = 0
    for s in scenes:
        d = bop.read_json(s / "shard_summary.json")
        n += int(d["images"])
        for k, v in d["counts"].items():
            total.setdefault(k, Counter()).update(v)
    meta_path = root / bop.DATASET_FILE
    meta = bop.read_json(meta_path)
    meta["splits"][split]["complete"] = n == images
    meta["splits"][split]["images_written"] = n
    bop.write_json(meta_path, meta, indent=1)
    bop_params.write_dataset_params(root)
    return {k: dict(sorted(v.items())) for k, v in total.items()}

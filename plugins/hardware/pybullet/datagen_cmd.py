"""``cell datagen``: synthetic BOP + COCO-grounding training data; ``check`` and ``show``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cell.core.errors import UsageError

LANGUAGE_SPLITS: tuple[str, ...] = ("train", "held_out", "novel")
"""Choices of ``--language-split``: :data:`cell.core.language.templates.SPLITS`, spelled out so that
building the parser does not import the language package (and numpy); a test keeps them equal."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``datagen`` (with the sub-verbs ``check`` and ``show``)."""
    p = sub.add_parser("datagen", help="render synthetic training data (BOP + COCO grounding)",
                       description="Render N annotated images into DIR (BOP layout + grounding_<split>.json). "
                                   "Deterministic per --seed, whatever --workers; a rerun resumes. "
                                   "`cell datagen check DIR` validates, `cell datagen show DIR` draws one image.")
    p.add_argument("--out", metavar="DIR", type=Path, help="dataset folder (created; a rerun resumes)")
    p.add_argument("--images", type=int, default=1000, help="number of images (default 1000)")
    p.add_argument("--split", default="train",
                   help="split name, e.g. train or val (default train); a training split rendered by "
                        "--renderer blender is written as BOP's train_pbr")
    p.add_argument("--seed", type=int, default=0, help="dataset seed; use different seeds for train and val")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1); CPUs of a local Ray")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="local multiprocessing (default) or one Ray task per shard")
    p.add_argument("--address", default=None, help="Ray cluster address (with --executor ray; default: local Ray)")
    p.add_argument("--shard-size", type=int, default=None, help="images per shard / BOP scene (default 100)")
    p.add_argument("--width", type=int, default=None, help="image width px (default 640; height scales 4:3)")
    p.add_argument("--language-split", choices=list(LANGUAGE_SPLITS), default=None,
                   help="instructions: the training phrasings and templates (train, default), the held-out "
                        "phrasings and templates (held_out), or the held-out phrasings with novel templates (novel)")
    p.add_argument("--sensor", choices=["ideal", "d435i"], default=None,
                   help="camera model: exact depth and render colours (ideal, default) or what a RealSense D435i "
                        "delivers (d435i: depth noise, holes, registration error, colour noise; docs/simulation.md)")
    p.add_argument("--renderer", choices=["tinyrenderer", "blender"], default=None,
                   help="images: PyBullet's TinyRenderer (default) or Blender's Cycles path tracer (photoreal; "
                        "the same scenes, poses and annotations; needs cell-assembly[photoreal]; docs/datagen.md)")
    p.add_argument("--samples", type=int, default=None, help="blender: Cycles samples per pixel (default 16)")
    p.add_argument("--denoise", action=argparse.BooleanOptionalAction, default=None,
                   help="blender: Open Image Denoise on every image (default on)")
    p.add_argument("--blender-device", choices=["CPU", "CUDA", "OPTIX", "HIP", "ONEAPI", "METAL"], default=None,
                   help="blender: Cycles device (default CPU; a rerun may change it)")
    p.add_argument("--blender-threads", type=int, default=None,
                   help="blender: Cycles CPU threads per worker (default: the cores shared out between the workers)")
    p.add_argument("--force", action="store_true", help="write into an existing non-dataset folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=cmd_datagen)
    ds = p.add_subparsers(dest="datagen_command", metavar="{check,show,params}")
    c = ds.add_parser("check", help="validate a dataset; exit 1 listing problems")
    c.add_argument("dir", type=Path)
    c.add_argument("--max-images", type=int, default=None, help="check the files of at most this many images per split")
    c.set_defaults(func=cmd_check)
    s = ds.add_parser("show", help="draw one image's annotations (boxes, phrases, contours, pose axes)")
    s.add_argument("dir", type=Path)
    s.add_argument("--index", type=int, default=0, help="image index (COCO image id)")
    s.add_argument("--split", default=None, help="split (default: the first one)")
    s.add_argument("--out", type=Path, required=True, help="PNG file to write")
    s.set_defaults(func=cmd_show)
    bp = ds.add_parser("params", help="print the dataset's entry for bop_toolkit's dataset_params.py",
                       description="Print the lines to add to bop_toolkit_lib/dataset_params.py for this dataset "
                                   "(object ids, symmetric objects, per split image size, scene ids and the "
                                   "measured distance / azimuth / elevation ranges), measured from its files; "
                                   "docs/datagen.md, 'Reading the data with bop_toolkit'.")
    bp.add_argument("dir", type=Path)
    bp.add_argument("--name", default=None, help="the dataset name bop_toolkit will use (default: the folder's name)")
    bp.add_argument("--json", action="store_true", help="print the entry as one JSON object instead")
    bp.set_defaults(func=cmd_params)


def _summary_lines(rep) -> list[str]:  # type: ignore[no-untyped-def]
    lines = [f"dataset: {rep.root}  split: {rep.split}  images: {rep.images}",
             f"rendered now: {rep.rendered} in {rep.seconds:.1f} s ({rep.images_per_s:.2f} images/s); "
             f"finished shards skipped: {rep.skipped_shards}"]
    for key in ("block_type", "color", "action", "target_type", "base_type", "template", "blocks_per_image"):
        counts = rep.counts.get(key, {})
        lines.append(f"{key + ':':<17}" + "  ".join(f"{k}={v}" for k, v in counts.items()))
    return lines


def cmd_datagen(args: argparse.Namespace) -> int:
    """Generate (or resume) a split."""
    import dataclasses

    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import generate_dataset
    if args.out is None:
        raise UsageError("datagen needs --out DIR (or a sub-verb: check, show)")
    cfg = DatagenConfig()
    if args.shard_size is not None:
        cfg = dataclasses.replace(cfg, shard_size=args.shard_size)
    if args.width is not None:
        cfg = dataclasses.replace(cfg, width=args.width, height=args.width * 3 // 4)
    if args.language_split is not None:
        cfg = dataclasses.replace(cfg, language_split=args.language_split)
    if args.sensor is not None:
        cfg = dataclasses.replace(cfg, sensor=args.sensor)
    cfg = _with_renderer(cfg, args)
    if args.images < 1 or args.workers < 1:
        raise UsageError("--images and --workers must be ≥ 1")
    rep = generate_dataset(args.out, images=args.images, split=args.split, seed=args.seed, workers=args.workers,
                           executor=args.executor, address=args.address,
                           config=cfg, force=args.force, progress=not args.no_progress, stream=sys.stderr)
    if args.json:
        from cell.core.cli.output import emit_json
        emit_json({"root": str(rep.root), "split": rep.split, "images": rep.images, "rendered": rep.rendered,
                   "skipped_shards": rep.skipped_shards, "seconds": rep.seconds, "images_per_s": rep.images_per_s,
                   "counts": rep.counts})
    else:
        sys.stdout.write("\n".join(_summary_lines(rep)) + "\n")
    return 0


def _with_renderer(cfg, args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """``cfg`` with ``--renderer`` and the Blender options applied (the options need the blender renderer)."""
    import dataclasses
    if args.renderer is not None:
        cfg = dataclasses.replace(cfg, renderer=args.renderer)
    options = {"samples": args.samples, "denoise": args.denoise, "device": args.blender_device,
               "threads": args.blender_threads}
    given = {k: v for k, v in options.items() if v is not None}
    if not given:
        return cfg
    if cfg.renderer != "blender":
        raise UsageError("--samples, --denoise, --blender-device and --blender-threads need --renderer blender")
    from cell.core.errors import ValidationError
    try:
        return dataclasses.replace(cfg, blender=dataclasses.replace(cfg.blender, **given))
    except ValidationError as exc:
        raise UsageError(str(exc)) from exc


def cmd_check(args: argparse.Namespace) -> int:
    """Validate a dataset; exit 1 listing the problems."""
    from cell.core.datagen.check import check_dataset
    probs = check_dataset(args.dir, max_images=args.max_images)
    if probs:
        shown = probs[:200]
        sys.stdout.write("\n".join(shown) + "\n")
        if len(probs) > len(shown):
            sys.stdout.write(f"… and {len(probs) - len(shown)} more\n")
        sys.stdout.write(f"{len(probs)} problem(s) in {args.dir}\n")
        return 1
    sys.stdout.write(f"{args.dir}: ok\n")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    """Draw one image's annotations."""
    from cell.core.datagen.show import write_show
    out = write_show(args.dir, args.index, args.out, args.split)
    sys.stdout.write(f"wrote {out}\n")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    """Print the bop_toolkit ``dataset_params.py`` entry of a dataset."""
    from cell.core.datagen import bop
    from cell.core.datagen.bop_params import dataset_params, python_entry
    if not (args.dir / bop.DATASET_FILE).exists():
        raise UsageError(f"{args.dir} is not a cell dataset (no {bop.DATASET_FILE})")
    params = dataset_params(args.dir, args.name)
    if args.json:
        from cell.core.cli.output import emit_json
        emit_json(params)
    else:
        sys.stdout.write(python_entry(params))
    return 0

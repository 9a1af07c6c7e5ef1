"""``cell train grounding`` and ``cell eval grounding``.

``train grounding`` trains the ``mdetr`` plugin's network (:mod:`cell.plugins.grounding.mdetr.train`).
``eval grounding`` scores any plugin's grounding stage on a ``cell datagen`` folder with the
paper's Table I (COCO AP / AP50 / AP75 over target and base boxes, precision@1 per role).
The verbs attach to existing ``train`` / ``eval`` parsers when other modules created them.
"""

from __future__ import annotations

import argparse
import json
import time

import structlog
from pathlib import Path
from typing import Any

from cell.core.cli.common import plugin_options, verb_subparsers
from cell.core.cli.output import emit_json, err, say

log = structlog.get_logger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``train grounding`` and ``eval grounding``."""
    tsub = verb_subparsers(sub, "train", "train a learned stage")
    t = tsub.add_parser("grounding", help="train the mdetr grounding network",
                        description="Train MDETR on a `cell datagen` folder; writes OUT (safetensors), "
                                    "OUT.state.safetensors (resume), OUT.curves.csv/.png, OUT.metrics.json and "
                                    "MODEL_CARD.md beside OUT.")
    t.add_argument("--data", required=True, metavar="DIR[,DIR…]",
                   help="training data folder(s) (cell datagen; several joined by commas)")
    t.add_argument("--val-data", default="", metavar="DIR", help="validation data folder (another seed)")
    t.add_argument("--out", required=True, metavar="FILE", help="weights file (.safetensors)")
    t.add_argument("--epochs", type=float, default=10.0, help="epochs (upper bound; --max-minutes also stops)")
    t.add_argument("--max-minutes", type=float, default=70.0, help="training time budget (minutes)")
    t.add_argument("--batch-size", type=int, default=16)
    t.add_argument("--lr", type=float, default=3e-4)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=1, help="torch threads (default 1, leaving the other cores to data loading and evaluations)")
    t.add_argument("--val-every", type=int, default=500, help="steps between validations / checkpoints")
    t.add_argument("--val-images", type=int, default=200, help="validation images used periodically")
    t.add_argument("--limit", type=int, default=0, help="use only the first N training images")
    t.add_argument("--text-model", default="minilm", help="language model: minilm or a local HF folder")
    t.add_argument("--image-size", default="256x192", help="network input WxH")
    t.add_argument("--queries", type=int, default=10, help="decoder queries")
    t.add_argument("--no-query-selection", action="store_true", help="learned queries as in MDETR (slower to converge)")
    t.add_argument("--follow", action="store_true",
                   help="data still being generated: re-scan DIR (and --val-data) at every validation and add "
                        "finished shards (the run is then not bit-reproducible)")
    t.add_argument("--p-negative", type=float, default=0.15,
                   help="fraction of captions whose target or base phrase is replaced by an absent block")
    t.add_argument("--warmup", type=int, default=200, help="warm-up steps")
    t.add_argument("--resume", action="store_true", help="continue from OUT.state.safetensors")
    t.add_argument("--init", default="", metavar="FILE",
                   help="start from these weights (fine-tuning; the architecture is the file's, a fresh optimiser "
                        "and schedule)")
    t.add_argument("--devices", type=int, default=1, metavar="N",
                   help="train with N processes (DistributedDataParallel under torchrun: one per GPU, else gloo "
                        "on CPUs); --batch-size stays the global batch (docs/scaling.md)")
    t.set_defaults(func=cmd_train_grounding)

    c = tsub.add_parser("colours", help="train mdetr's block-colour classifier",
                        description="Train the pixel colour classifier the mdetr grounder's colour checks use "
                                    "(plugins/grounding/mdetr/colours.py) on the visible masks of `cell datagen` "
                                    "folders; writes OUT (safetensors) and prints its metrics.")
    c.add_argument("--data", required=True, metavar="DIR[,DIR…]", help="training data folder(s), joined by commas")
    c.add_argument("--out", required=True, metavar="FILE", help="weights file (.safetensors)")
    c.add_argument("--images", type=int, default=1500, help="images used from each folder")
    c.add_argument("--epochs", type=int, default=6)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--val-data", default="", metavar="DIR[,DIR…]", help="folders to report block accuracy on")
    c.add_argument("--val-images", type=int, default=300)
    c.add_argument("--threads", type=int, default=1, help="torch threads")
    c.set_defaults(func=cmd_train_colours)

    esub = verb_subparsers(sub, "eval", "evaluate")
    e = esub.add_parser("grounding", parents=[plugin_options()], help="Table I of a grounding plugin",
                        description="COCO AP/AP50/AP75 (pycocotools) over the target and base boxes and "
                                    "precision@1 per role of the grounding stage of --plugins on DIR.")
    e.add_argument("--data", required=True, metavar="DIR", help="data folder (cell datagen)")
    e.add_argument("--limit", type=int, default=0, help="first N images only")
    e.add_argument("--skip", type=int, default=0, help="leave out the first N images")
    e.add_argument("--absent", action="store_true",
                   help="also measure refusals of absent-referent captions (absent_refused)")
    e.add_argument("--network-only", action="store_true",
                   help="score the grounding plugin's network alone, the paper's setting: RGB only, the instruction "
                        "as given, the best box per role, no rule-based checks and no refusals (refused for a plugin "
                        "without a network of its own)")
    e.add_argument("--no-depth", action="store_true",
                   help="RGB only (the paper's setting): do not give the stage the data's depth images")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument("--out", default=None, metavar="FILE", help="also write the JSON to FILE")
    e.add_argument("--force", action="store_true", help="replace an existing --out file")
    e.set_defaults(func=cmd_eval_grounding)


def cmd_train_colours(args: argparse.Namespace) -> int:
    """Train the mdetr colour classifier."""
    import torch

    from cell.plugins.grounding.mdetr.colours import train_colours

    dirs = [d for d in args.data.split(",") if d]
    missing = [d for d in dirs + [v for v in args.val_data.split(",") if v] if not Path(d).is_dir()]
    if missing:
        err(f"no such data folder: {', '.join(missing)}")
        return 2
    torch.set_num_threads(max(args.threads, 1))
    res = train_colours(dirs, args.out, images=args.images, epochs=args.epochs, seed=args.seed,
                        val_dirs=[v for v in args.val_data.split(",") if v], val_images=args.val_images)
    say(json.dumps(res))
    return 0


def cmd_train_grounding(args: argparse.Namespace) -> int:
    """Train the mdetr network."""
    from cell.core.distributed import ddp
    if args.devices > 1 and not ddp.under_torchrun():
        if args.batch_size % args.devices or args.follow:
            err("--devices N needs --batch-size (the global batch) divisible by N, and no --follow")
            return 2
        return ddp.relaunch_with_torchrun(args.devices)
    from cell.plugins.grounding.mdetr.config import MdetrModelConfig, TrainConfig
    from cell.plugins.grounding.mdetr.train import train

    w, h = (int(v) for v in args.image_size.lower().split("x"))
    model = MdetrModelConfig(image_size=(w, h), num_queries=args.queries, query_selection=not args.no_query_selection)
    cfg = TrainConfig(data=args.data, out=args.out, val_data=args.val_data, epochs=args.epochs,
                      max_minutes=args.max_minutes, batch_size=args.batch_size, lr=args.lr, seed=args.seed,
                      threads=args.threads, val_every=args.val_every, val_images=args.val_images,
                      limit_images=args.limit, follow=args.follow, p_negative=args.p_negative, warmup_steps=args.warmup, text_model=args.text_model, resume=args.resume, init=args.init, model=model)
    proc = ddp.init_process() if ddp.under_torchrun() else None
    res = train(cfg, dist=proc)
    if proc is not None:  # on success only: a failed rank exits, and torchrun stops the others
        ddp.finish(proc)
    if proc is None or proc.is_main:
        say(json.dumps(res, default=float))
    return 0


def evaluate_stage(stage: Any, data_dir: str, limit: int = 0, absent: bool = False, skip: int = 0,
                   use_depth: bool = True, network_only: bool = False) -> dict[str, Any]:
    """Table I of a set-up grounding ``stage`` on ``data_dir``, through the stage contract as a
    user meets it: every image is grounded with ``ground``, and a refusal (any
    :class:`GroundingError`) is a miss for AP and P@1; ``refused`` counts them. ``absent``:
    also ground each image's absent-referent caption (one phrase names a colour no visible block
    has) and report ``absent_refused``, the fraction answered with :class:`NothingGrounded`.
    ``skip``: leave out the first N images (e.g. those a threshold was calibrated on).
    ``use_depth``: give the stage the data's depth images (with their intrinsics) where present.
    ``network_only``: score the stage's network alone (:meth:`Grounder.ground_network`: RGB, the
    instruction as given, no checks, no refusals; the paper's setting) instead of ``ground``."""
    import numpy as np

    from cell.core.data import Camera, CameraIntrinsics, Observation
    from cell.core.errors import GroundingError, ValidationError
    from cell.plugins.grounding.mdetr.data import load_examples, read_depth_of, read_resized
    from cell.plugins.grounding.mdetr.eval import table_one

    from cell.core.errors import NothingGrounded
    from cell.plugins.grounding.mdetr.data import absent_variant

    exs = load_examples(data_dir, limit=limit + skip if limit else 0)[skip:]
    preds: list[Any] = []
    refused = 0
    absent_refused = 0
    with_depth = 0
    t0 = time.perf_counter()
    from tqdm import tqdm

    for ex in tqdm(exs, desc="eval grounding", unit="img", disable=len(exs) < 50):
        rgb = read_resized(ex.path, (ex.width, ex.height))
        K = np.asarray(ex.extra.get("K") or [[ex.width, 0, ex.width / 2], [0, ex.width, ex.height / 2], [0, 0, 1]])
        dk = read_depth_of(ex) if use_depth and not network_only else None
        depth = None
        if dk is not None:
            depth, K = dk
            with_depth += 1
        try:
            obs = Observation(rgb=rgb, camera=Camera(CameraIntrinsics.from_K(K, ex.width, ex.height), np.eye(4)),
                              depth=depth)
        except ValidationError as exc:  # e.g. no depth at all (closer than the sensor's range): a miss
            log.warning("image refused as input", image=str(ex.path), error=str(exc))
            refused += 1
            preds.append(None)
            continue
        if absent and not network_only:
            try:
                stage.ground(obs, absent_variant(ex)[1])
            except NothingGrounded:
                absent_refused += 1
            except GroundingError:
                pass
        try:
            g = stage.ground_network(obs, ex.caption) if network_only else stage.ground(obs, ex.caption)
            preds.append({"target": (g.target.box_xyxy, g.target.score), "base": (g.base.box_xyxy, g.base.score)})
        except GroundingError:
            refused += 1
            preds.append(None)
    m = table_one([e.boxes for e in exs], preds, [(e.width, e.height) for e in exs])
    m["refused"] = refused
    m["images_with_depth"] = with_depth
    m["network_only"] = network_only
    if absent:
        m["absent_refused"] = absent_refused / max(len(exs), 1)
    m["seconds_per_image"] = (time.perf_counter() - t0) / max(len(exs), 1)
    return m


def cmd_eval_grounding(args: argparse.Namespace) -> int:
    """Evaluate the grounding stage of --plugins."""
    if args.out:
        from cell.core.cli.output import check_out_file
        check_out_file(Path(args.out), force=args.force)
    data = Path(args.data)
    if not ((data / "dataset.json").is_file() or list(data.glob("grounding_*.json"))
            or list(data.glob("*/*/scene_grounding.json"))):
        err(f"--data {args.data} is not a cell datagen folder (no dataset.json or grounding file)")
        return 2
    from cell.core.session import open_session
    from cell.core.stages import StageContext

    session = open_session(plugins=args.plugins or getattr(args, "global_plugins", None), stages=args.stage,
                           sets=args.sets, config_path=args.config, needed=["grounding"])
    entry = session.entries["grounding"]
    stage = entry.create(session.stage_configs.get("grounding"))
    stage.setup(StageContext(plugin=entry.plugin))
    try:
        m = evaluate_stage(stage, args.data, args.limit, absent=args.absent, skip=args.skip,
                           use_depth=not args.no_depth, network_only=args.network_only)
    finally:
        stage.close()
    m["plugin"] = entry.plugin
    m["data"] = str(args.data)
    if args.out:
        Path(args.out).write_text(json.dumps(m, indent=1))
    if args.json:
        emit_json(m)
    else:
        say(f"grounding plugin {entry.plugin} on {args.data} ({m['n_images']} images)")
        say(f"  AP {m['AP']:.3f}  AP50 {m['AP50']:.3f}  AP75 {m['AP75']:.3f}   "
            f"P@1 target {m['p_at_1_target']:.3f}  base {m['p_at_1_base']:.3f}   refused {m['refused']}")
        say("  paper (ResNet-101 MDETR): AP 0.794  AP50 0.990  AP75 0.930")
    if m["n_images"] and m["refused"] >= m["n_images"]:
        err(f"every one of the {m['n_images']} images was refused: the figures measure nothing")
        return 1
    return 0

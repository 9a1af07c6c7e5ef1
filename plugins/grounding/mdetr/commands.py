"""The mdetr plugin's commands: ``cell train grounding`` (the network) and ``cell train
colours`` (the block-colour classifier)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cell.core.cli.output import err, say


def add_commands(groups) -> None:  # type: ignore[no-untyped-def]
    """Add ``train grounding`` and ``train colours`` to ``cell train``."""
    tsub = groups("train")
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

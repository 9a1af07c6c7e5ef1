"""The lanpose plugin's command ``cell train pose``: the three training stages of the LanPose
network, its curves and model card."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from cell.core.cli.output import err, say
from cell.core.errors import CellError


def add_commands(groups) -> None:  # type: ignore[no-untyped-def]
    """Add ``train pose`` to ``cell train``."""
    t = groups("train").add_parser(
        "pose", help="train the LanPose pose network (two stages + the type head) on a datagen folder",
        description="Stage 1 trains the direct 6D pose branch, stage 2 the language-integrated assembly branch "
                    "(direct branch frozen), stage 3 the block-type head (direct branch frozen). Writes FILE (safetensors), FILE.md (model card), FILE.csv/.png "
                    "(training curves) and FILE.ckpt/ (resumable checkpoint).")
    t.add_argument("--data", type=Path, required=True, metavar="DIR[,DIR…]",
                   help="cell datagen dataset folder(s), several joined by commas (e.g. ideal and D435i renders)")
    t.add_argument("--out", type=Path, required=True, metavar="FILE", help="output weights (.safetensors)")
    t.add_argument("--stage1-minutes", type=float, default=40.0, help="wall-time budget of stage 1 (default 40)")
    t.add_argument("--stage2-minutes", type=float, default=20.0, help="wall-time budget of stage 2 (default 20)")
    t.add_argument("--stage3-minutes", type=float, default=6.0, help="wall-time budget of stage 3, the type head (default 6)")
    t.add_argument("--stage1-steps", type=int, default=0, help="fixed step count of stage 1 (overrides minutes)")
    t.add_argument("--stage2-steps", type=int, default=0, help="fixed step count of stage 2 (overrides minutes)")
    t.add_argument("--stage3-steps", type=int, default=0, help="fixed step count of stage 3 (overrides minutes)")
    t.add_argument("--stages", default="1,2,3",
                   help="stages to run (default 1,2,3; '2' or '3' with --init trains the language branch or the type "
                        "head only)")
    t.add_argument("--no-type-head", action="store_true", help="no block-type head (and no stage 3)")
    t.add_argument("--init", type=Path, default=None, metavar="FILE", help="start from these weights")
    t.add_argument("--fresh-language", action="store_true",
                   help="with --init: take the geometry branch from FILE and start the language branch afresh "
                        "(the Table IV variants: --fusion, --assembly-param)")
    t.add_argument("--batch", type=int, default=32, help="ROIs per step (default 32)")
    t.add_argument("--lr", type=float, default=1e-3, help="peak Adam learning rate (default 1e-3)")
    t.add_argument("--variants", type=int, default=3, help="dynamic zoom-in crops cached per block (default 3)")
    t.add_argument("--val-every", type=int, default=500, help="steps between validations and checkpoints")
    t.add_argument("--val-images", type=int, default=200, help="training images held out for validation")
    t.add_argument("--threads", type=int, default=1, help="torch threads (default 1, leaving the other cores to data loading and evaluations)")
    t.add_argument("--seed", type=int, default=0, help="training seed")
    t.add_argument("--max-images", type=int, default=0, help="use only the first N images (0 = all)")
    t.add_argument("--cache", type=Path, default=None, metavar="DIR", help="ROI cache folder (default: beside --out)")
    t.add_argument("--text-model", default="minilm", help="text encoder: 'minilm' or a local Hugging Face folder")
    t.add_argument("--fusion", default="cross_attention", choices=["cross_attention", "concat"],
                   help="ablation: image–text fusion of the language branch")
    t.add_argument("--assembly-param", default="absolute", choices=["absolute", "relative", "canonical"],
                   help="absolute P_assembly (camera frame, the paper), relative ΔP to the base (ablation) or ΔP to the base's view-canonical frame")
    t.add_argument("--refresh-every", type=int, default=0,
                   help="re-scan --data every N steps and add new scene folders (a dataset still being generated)")
    t.add_argument("--resume", action="store_true", help="continue from FILE.ckpt/")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--devices", type=int, default=1, metavar="N",
                   help="train with N processes (DistributedDataParallel under torchrun: one per GPU, else gloo "
                        "on CPUs); --batch stays the global batch (docs/scaling.md)")
    t.set_defaults(func=cmd_train_pose)


def cmd_train_pose(args: argparse.Namespace) -> int:
    """Train LanPose and write the weights, curves and model card."""
    from cell.core.distributed import ddp
    if args.fresh_language and args.init is None:
        err("--fresh-language starts the language branch afresh on the geometry branch of --init FILE: give --init")
        return 2
    if args.devices > 1 and not ddp.under_torchrun():
        if args.batch % args.devices or args.refresh_every:
            err("--devices N needs --batch (the global batch) divisible by N, and no --refresh-every")
            return 2
        return ddp.relaunch_with_torchrun(args.devices)
    from cell.plugins.pose.lanpose.card import write_model_card
    from cell.plugins.pose.lanpose.config import ModelConfig, TrainConfig
    from cell.plugins.pose.lanpose.train import train
    proc = ddp.init_process() if ddp.under_torchrun() else None
    try:
        mcfg = ModelConfig(fusion=args.fusion, assembly_param=args.assembly_param, type_head=not args.no_type_head)
        tcfg = TrainConfig(stage1_minutes=args.stage1_minutes, stage2_minutes=args.stage2_minutes,
                           stage3_minutes=args.stage3_minutes, stage1_steps=args.stage1_steps,
                           stage2_steps=args.stage2_steps, stage3_steps=args.stage3_steps, batch=args.batch, lr=args.lr,
                           variants=args.variants, val_every=args.val_every, val_images=args.val_images,
                           threads=args.threads, seed=args.seed, max_images=args.max_images,
                           refresh_every=args.refresh_every)
        stages = tuple(int(s) for s in args.stages.split(",") if s.strip())
        if args.no_type_head:
            stages = tuple(s for s in stages if s != 3)
        command = "cell " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        summary = train(args.data, args.out, mcfg=mcfg, tcfg=tcfg, cache_dir=args.cache, text_model=args.text_model,
                        resume=args.resume, progress=not args.no_progress, command=command, stages=stages,
                        init=args.init, fresh_language=args.fresh_language, dist=proc)
        if proc is None or proc.is_main:
            write_model_card(args.out, summary=summary, data=str(args.data), seed=args.seed, command=command)
    except (CellError, ValueError) as exc:
        err(str(exc))
        return 2
    if proc is not None:  # on success only: a failed rank exits, and torchrun stops the others
        ddp.finish(proc)
    if proc is None or proc.is_main:
        say(f"wrote {args.out} and {Path(args.out).with_suffix('.md')}")
    return 0

"""``cell eval grounding``: any plugin's grounding stage on a ``cell datagen`` folder, scored
with the paper's Table I (COCO AP / AP50 / AP75 over target and base boxes, precision@1 per
role) through the stage contract (:mod:`cell.core.evaluation.grounding`)."""

from __future__ import annotations

import argparse
import json

import structlog
from pathlib import Path

from cell.core.cli.common import plugin_options, verb_subparsers
from cell.core.cli.output import emit_json, err, say

log = structlog.get_logger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``eval grounding``."""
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
    from cell.core.evaluation.grounding import evaluate_grounding
    from cell.core.session import open_session
    from cell.core.stages import StageContext

    session = open_session(plugins=args.plugins or getattr(args, "global_plugins", None), stages=args.stage,
                           sets=args.sets, config_path=args.config, needed=["grounding"])
    entry = session.entries["grounding"]
    stage = entry.create(session.stage_configs.get("grounding"))
    stage.setup(StageContext(plugin=entry.plugin))
    try:
        m = evaluate_grounding(stage, args.data, args.limit, absent=args.absent, skip=args.skip,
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

"""``cell eval pose``: Table II of any plugin's pose stage on a ``cell datagen`` folder, through
the stage contract (:mod:`cell.core.evaluation.pose`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cell.core.cli.common import plugin_options, verb_subparsers
from cell.core.cli.output import emit_json, emit_table, err, say
from cell.core.errors import CellError


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add ``eval pose``."""
    e = verb_subparsers(sub, "eval", "evaluate").add_parser(
        "pose", parents=[plugin_options()], help="Table II: ADD(-S) and n°n cm of object and assembly poses",
        description="Run the pose plugin on every image of a datagen folder with ground-truth boxes (or a grounding "
                    "plugin's) and report ADD(-S) at 0.02d/0.05d/0.1d, 2°2cm and 5°5cm (percent) per block type "
                    "and mean, for the object poses (target and base) and the assembly pose.")
    e.add_argument("--data", type=Path, required=True, metavar="DIR", help="cell datagen dataset folder")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument("--grounding", default=None, metavar="NAME", help="take boxes from this grounding plugin")
    e.add_argument("--plots", type=Path, default=None, metavar="DIR", help="write accuracy curves and overlays")
    e.add_argument("--weights", type=Path, default=None, metavar="FILE", help="weights of the pose plugin (= --set PLUGIN.weights=FILE)")
    e.add_argument("--rows", type=Path, default=None, metavar="FILE",
                   help="also write one JSON line per image: each pose's ADD(-S) error, rotation and translation "
                        "error, or why the estimate failed")
    e.add_argument("--max-images", type=int, default=0, help="evaluate only the first N images")
    e.add_argument("--threads", type=int, default=0, help="torch threads (0 = default)")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.add_argument("--read-action", action="store_true",
                   help="with ground-truth boxes, also pass the action the learned instruction reader reads from "
                        "the instruction (as the mdetr grounder does); lanpose then snaps to that action's assembly")
    e.add_argument("--network-only", action="store_true",
                   help="score the pose plugin's network alone, the paper's setting: RGB only, the regressed poses, "
                        "no depth refinement and no catalogue (refused for a plugin without a network of its own)")
    e.set_defaults(func=cmd_eval_pose)


def cmd_eval_pose(args: argparse.Namespace) -> int:
    """Evaluate a pose plugin on a datagen folder (Table II)."""
    if not (Path(args.data) / "dataset.json").is_file():  # before the heavy imports
        err(f"--data {args.data} is not a cell datagen folder (no dataset.json)")
        return 2
    from cell.core.evaluation.pose import METRICS, evaluate
    from cell.core.session import open_session
    try:
        session = open_session(plugins=args.plugins or getattr(args, "global_plugins", None), stages=args.stage, sets=args.sets,
                               config_path=args.config, needed=["pose"])
        entry = session.entries["pose"]
        pose_names = [entry.plugin]
        import dataclasses
        overrides = {"weights": None if args.weights is None else str(args.weights),
                     "threads": args.threads or None}
        cfg = session.stage_configs["pose"]  # the config file and --set, then the dedicated flags
        for key, value in overrides.items():
            if value is None:
                continue
            if key not in {f.name for f in dataclasses.fields(cfg)}:
                err(f"pose plugin {pose_names[0]!r} has no setting {key!r}")
                return 2
            cfg = dataclasses.replace(cfg, **{key: value})
        est = entry.create(cfg)
        est.setup()
        grounder = None
        if args.grounding:
            from cell.core.evaluation.pose import make_grounder
            grounder = make_grounder(args.grounding)
        res = evaluate(args.data, est, grounder=grounder, plots=args.plots, max_images=args.max_images,
                       progress=not args.no_progress, read_action=args.read_action, network_only=args.network_only,
                       rows=args.rows)
        res["plugin"] = pose_names[0]
    except CellError as exc:
        err(str(exc))
        return 2
    every_failed = res["images"] > 0 and res.get("failures", 0) >= res["images"]
    if args.json:
        emit_json(res)
    else:
        for part in ("object", "assembly"):
            say(f"{part} pose ({res['images']} images, boxes: {res['boxes']})")
            rows = [[b] + [f"{v[m]:.2f}" for m in METRICS] for b, v in res[part]["per_block"].items()]
            rows.append(["mean"] + [f"{res[part]['mean'][m]:.2f}" for m in METRICS])
            emit_table(rows, ["block"] + list(METRICS))
    if every_failed:
        err(f"every one of the {res['images']} estimates failed: the figures measure nothing (see the log)")
        return 1
    return 0


"""``cell run``: one assembly episode."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from cell.core.cli.common import plugin_options
from cell.core.cli.output import check_out_dir, emit_json, say, write_result_dir
from cell.core.data import EpisodeResult, StageRecord
from cell.core.errors import PluginError, UsageError
from cell.core.orchestrator import Orchestrator, Pipeline
from cell.core.session import Session, open_session


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``run``."""
    p = sub.add_parser("run", parents=[plugin_options()], help="run one assembly episode",
                       description="Run one episode: capture, ground, estimate poses, plan grasp and motion, "
                                   "execute, verify. Exit 0 on success, 1 on a failed episode, 2 on usage errors.")
    p.add_argument("--instruction", metavar="TEXT", help="the assembly instruction (simulation: default from the scene)")
    p.add_argument("--seed", type=int, default=0, help="episode seed (simulation: selects the scene)")
    p.add_argument("--out", metavar="DIR", type=Path, help="write result.json and the resolved config.json here")
    p.add_argument("--force", action="store_true", help="replace the result an existing --out folder holds")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--gui", action="store_true",
                   help="open the simulator window (a driver with a `gui` setting; same as --set DRIVER.gui=true)")
    p.add_argument("--record", metavar="FILE.mp4", type=Path,
                   help="write a video of the episode with the instruction and stage overlaid (needs a loaded plugin "
                        "that records episodes; the pybullet plugin's adds a third-person view and frames during "
                        "execution)")
    p.set_defaults(func=cmd_run)


def with_gui(session: Session) -> None:
    """Turn on the simulator window of the session's driver (its config's ``gui`` field);
    :class:`UsageError` for a driver without one."""
    entry = session.entries.get("driver")
    cfg = session.stage_configs.get("driver")
    if entry is None or cfg is None or "gui" not in {f.name for f in dataclasses.fields(cfg)}:
        raise UsageError(f"--gui: the driver {entry.plugin if entry else '(none)'!r} has no simulator window")
    session.stage_configs["driver"] = dataclasses.replace(cfg, gui=True)


def attach_recorder(pipeline: Pipeline, path: Path) -> Any:
    """The episode recorder a loaded plugin provides (hook ``cell_make_recorder``), attached
    to ``pipeline``; :class:`UsageError` when no loaded plugin records episodes."""
    rec = pipeline.hooks.hook.cell_make_recorder(path=Path(path), pipeline=pipeline) if pipeline.hooks else None
    if rec is None:
        raise UsageError("--record: no loaded plugin records episodes (the pybullet plugin does; add it to --plugins)")
    return rec


def summary_lines(res: EpisodeResult) -> list[str]:
    """Human-readable summary of an episode."""
    lines = [f"instruction: {res.instruction}",
             "plugins:     " + ", ".join(f"{k}={v}" for k, v in res.plugins.items())]
    for rec in res.stages:
        lines.append(f"  {rec.step:<10} {rec.plugin or '-':<20} {rec.seconds * 1000:9.1f} ms  {'ok' if rec.ok else 'FAILED'}")
    if res.success:
        extra = f" (assembly error {res.assembly_error_mm:.2f} mm)" if res.assembly_error_mm is not None else ""
        lines.append("result: SUCCESS" + extra)
    else:
        lines.append(f"result: FAILED at {res.failure_stage}: {res.error}")
    return lines


def cmd_run(args: argparse.Namespace) -> int:
    """Run one episode and report it."""
    if args.out:
        check_out_dir(args.out, holds="result.json", force=args.force)
    session = open_session(plugins=args.plugins or getattr(args, "global_plugins", None), stages=args.stage,
                           sets=args.sets, config_path=args.config)
    if args.gui:
        with_gui(session)
    try:
        pipeline = session.pipeline()
    except PluginError as exc:
        stage = exc.stage or "driver"
        names = {s: e.plugin for s, e in session.entries.items()}
        res = EpisodeResult(success=False, instruction=args.instruction or "", plugins=names,
                            stages=(StageRecord(stage, exc.plugin, 0.0, False),), failure_stage=stage,
                            error=str(exc), error_type=type(exc).__name__, seed=args.seed)
    else:
        orch = Orchestrator(pipeline)
        if args.record:
            attach_recorder(pipeline, args.record)
        try:
            orch.setup(seed=args.seed)
            res = orch.run_episode(seed=args.seed, instruction=args.instruction,
                                   out_dir=str(args.out) if args.out else None)
        finally:
            orch.close()
    if args.out:
        write_result_dir(args.out, res.to_json(), session.resolved())
    if args.json:
        emit_json(res.to_json())
    else:
        for line in summary_lines(res):
            say(line)
    return 0 if res.success else 1

"""``cell eval episodes``: N seeded episodes balanced over the 7 block types (the paper's
Table III: 20 per target type → 140), with per-episode JSONL, a summary and a printed table."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import structlog

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.cli.common import plugin_options
from cell.core.cli.output import emit_json, err, say
from cell.core.config import config_to_jsonable
from cell.core.data import EpisodeResult
from cell.core.errors import CellError, UsageError
from cell.core.orchestrator import Orchestrator
from cell.core.session import open_session

log = structlog.get_logger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``eval`` with its ``episodes`` verb."""
    p = sub.add_parser("eval", help="evaluate the cell over many episodes")
    esub = p.add_subparsers(dest="eval_verb", metavar="VERB")
    e = esub.add_parser("episodes", parents=[plugin_options()], help="run N seeded episodes balanced over target types",
                        description="Run N episodes with seeds S, S+1, …; episode i has target type "
                                    "BLOCK_TYPES[i mod 7]. Writes DIR/run.json (the settings), DIR/episodes.jsonl "
                                    "(a row per episode, as it ends), DIR/summary.json (always matching the rows) and "
                                    "DIR/summary.png (success by block and by action, failing stages), and prints a "
                                    "Table-III-like table. A DIR holding a run is refused unless "
                                    "--resume or --force. Exit 0 when all episodes ran, 130 when interrupted.")
    e.add_argument("--episodes", type=int, default=140, help="number of episodes (default 140 = 20 per block type)")
    e.add_argument("--seed", type=int, default=0, help="first seed")
    e.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")
    e.add_argument("--json", action="store_true", help="print the summary as one JSON object instead of the table")
    e.add_argument("--record-dir", type=Path, default=None, metavar="DIR",
                   help="write one video per episode, DIR/episode_SEED.mp4 (see cell run --record)")
    e.add_argument("--resume", action="store_true",
                   help="continue the run in --out: finished episodes are kept and skipped (same settings only)")
    e.add_argument("--force", action="store_true",
                   help="start again in a --out that holds a run; the old folder is moved to DIR.replaced-<time>")
    e.add_argument("--instructions", type=Path, default=None, metavar="FILE",
                   help="JSON lines {\"scene\": seed, \"instruction\": text}: what is said in each episode instead "
                        "of the scene's own instruction (e.g. benchmarks/blind_set/instructions.jsonl with --seed 1000)")
    e.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="local: one process, episodes in order (default); ray: one Ray task per episode")
    e.add_argument("--address", default=None, help="Ray cluster address (with --executor ray; default: a local Ray)")
    e.add_argument("--workers", type=int, default=None,
                   help="local processes running episodes side by side (default 1); with --executor ray: the CPUs "
                        "of the local Ray started without --address (default: all)")
    e.set_defaults(func=cmd_eval_episodes)

    def usage(args: argparse.Namespace) -> int:
        err("use: cell eval episodes …")
        return 2

    p.set_defaults(func=usage)


def _task_types(orch: Orchestrator) -> tuple[str | None, str | None]:
    """(target type, base type) of the current simulated task, where the oracle lists its blocks
    (:meth:`SimOracle.scene_blocks`)."""
    o = orch.p.oracle
    if o is None:
        return None, None
    try:
        t = o.task
        types = {b.id: b.type for b in o.scene_blocks(np.eye(4))}
    except (NotImplementedError, CellError):  # no scene built: the episode failed before (setup)
        return None, None
    return types.get(t.target_id), types.get(t.base_id)


def episode_row(res: EpisodeResult, target_type: str | None, base_type: str | None) -> dict[str, Any]:
    """The JSONL object of one episode."""
    task = res.extra.get("task", {})
    grounded = None
    if "target_id" in res.extra and task:
        grounded = bool(res.extra.get("target_id") == task.get("target_id") and res.extra.get("base_id") == task.get("base_id"))
    return {
        "seed": res.seed, "instruction": res.instruction, "target_type": target_type, "base_type": base_type,
        "action": task.get("action", res.extra.get("action")), "success": bool(res.success),
        "assembly_error_mm": res.assembly_error_mm, "failure_stage": res.failure_stage, "error": res.error,
        "grounded": grounded, "stages": _step_seconds(res), "survey_view": res.extra.get("survey_view"),
        **({"setup_failed": True} if res.extra.get("setup_failed") else {}),
    }


def _step_seconds(res: EpisodeResult) -> dict[str, float]:
    out: dict[str, float] = {}
    for r in res.stages:  # a step run at several survey views counts once, with its total time
        out[r.step] = round(out.get(r.step, 0.0) + r.seconds, 6)
    return out


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``episodes``, ``success_rate``, ``grounding_rate``, ``per_block``, ``failures_by_stage``
    (rates as fractions in 0..1) and ``survey``: how many episodes had survey views, the
    fraction that grounded only at a later view, and how often each view was the last used."""
    n = len(rows)
    per: dict[str, dict[str, Any]] = {}
    fails: dict[str, int] = {}
    for r in rows:
        b = per.setdefault(str(r["target_type"]), {"trials": 0, "succ": 0, "grd": 0})
        b["trials"] += 1
        b["succ"] += int(r["success"])
        b["grd"] += int(bool(r["grounded"]))
        if not r["success"]:
            fails[str(r["failure_stage"])] = fails.get(str(r["failure_stage"]), 0) + 1
    per_block = {k: {"trials": v["trials"], "success_rate": v["succ"] / v["trials"], "grounding_rate": v["grd"] / v["trials"]}
                 for k, v in per.items()}
    by_action: dict[str, list[int]] = {}
    for r in rows:
        by_action.setdefault(str(r.get("action")), []).append(int(r["success"]))
    per_action = {k: {"trials": len(v), "success_rate": sum(v) / len(v)} for k, v in sorted(by_action.items())}
    views: list[int] = [int(r["survey_view"]) for r in rows if r.get("survey_view") is not None]
    survey = {"episodes_with_a_survey": len(views),
              "needed_a_later_view": sum(int(v > 0) for v in views) / len(views) if views else 0.0,
              "view_used": {str(k): views.count(k) for k in sorted(set(views))}}
    return {"episodes": n, "success_rate": sum(int(r["success"]) for r in rows) / n if n else 0.0,
            "grounding_rate": sum(int(bool(r["grounded"])) for r in rows) / n if n else 0.0,
            "per_block": per_block, "per_action": per_action, "failures_by_stage": fails, "survey": survey}


def plot_summary(summary: dict[str, Any], path: Path) -> bool:
    """``path`` (PNG): success by target block type, by action, and the failing stages of the
    failed episodes. False (logged) where matplotlib is not installed."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.warning("no summary plot: matplotlib is not installed", hint='pip install "cell-assembly[learning]"')
        return False
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8), gridspec_kw={"width_ratios": [3, 3, 2]})
    for ax, key, title in ((axes[0], "per_block", "success by target block"), (axes[1], "per_action", "success by action")):
        items = list(summary[key].items())
        ax.bar([k for k, _ in items], [100 * v["success_rate"] for _, v in items], color="#4c8bd6")
        for i, (_, v) in enumerate(items):
            ax.text(i, 100 * v["success_rate"] + 1, str(v["trials"]), ha="center", fontsize=7, color="#555")
        ax.set_ylim(0, 108)
        ax.set_ylabel("success (%)")
        ax.set_title(title, fontsize=10)
        ax.tick_params(axis="x", labelrotation=35, labelsize=8)
    fails = summary["failures_by_stage"]
    axes[2].bar(list(fails) or ["none"], list(fails.values()) or [0], color="#d6604c")
    axes[2].set_title(f"failed episodes by stage ({sum(fails.values())} of {summary['episodes']})", fontsize=10)
    axes[2].tick_params(axis="x", labelrotation=35, labelsize=8)
    fig.suptitle(f"{summary['episodes']} episodes: {100 * summary['success_rate']:.1f} % success", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def table_lines(summary: dict[str, Any]) -> list[str]:
    """The summary laid out like the paper's Table III (one column per block type)."""
    types = [t for t in BLOCK_TYPES if t in summary["per_block"]] + \
            [t for t in summary["per_block"] if t not in BLOCK_TYPES]
    w = max(10, *(len(t) for t in types)) + 1
    head = "".ljust(16) + "".join(t.rjust(w) for t in types) + "total".rjust(w)
    pb = summary["per_block"]
    trials = "trials".ljust(16) + "".join(str(pb[t]["trials"]).rjust(w) for t in types) + str(summary["episodes"]).rjust(w)
    grd = "grounding (%)".ljust(16) + "".join(f"{100 * pb[t]['grounding_rate']:.1f}".rjust(w) for t in types) + \
        f"{100 * summary['grounding_rate']:.1f}".rjust(w)
    suc = "success (%)".ljust(16) + "".join(f"{100 * pb[t]['success_rate']:.1f}".rjust(w) for t in types) + \
        f"{100 * summary['success_rate']:.1f}".rjust(w)
    fails = ", ".join(f"{k}: {v}" for k, v in sorted(summary["failures_by_stage"].items())) or "none"
    lines = [head, trials, grd, suc, f"failures by stage: {fails}"]
    sv = summary.get("survey") or {}
    if sv.get("episodes_with_a_survey"):
        lines.append(f"survey: a later view was needed in {100 * sv['needed_a_later_view']:.1f} % of "
                     f"{sv['episodes_with_a_survey']} episodes (last view used: {sv['view_used']})")
    return lines


def _recorder(orch: Orchestrator, record_dir: Path | str | None):  # type: ignore[no-untyped-def]
    if record_dir is None:
        return None
    from cell.core.cli.run_cmd import attach_recorder
    return attach_recorder(orch.p, Path(record_dir) / "episode.mp4")


def run_episodes(plugins: str | None, n: int, seed: int, *, stages: list[str] | None = None, sets: list[str] | None = None,
                 config: str | None = None, progress: bool = True, jsonl: Path | None = None,
                 record_dir: Path | None = None, instructions: list[str] | None = None,
                 indices: list[int] | None = None, on_row: Any = None, session: Any = None) -> list[dict[str, Any]]:
    """Run ``n`` balanced episodes (seeds ``seed`` …) and return their rows; each row is also
    appended to ``jsonl`` and handed to ``on_row`` as it finishes. ``record_dir``: one video per
    episode; ``instructions``: what is said in episode i instead of the scene's own instruction;
    ``indices``: only these episodes (default all); ``session``: an open session to use."""
    if session is None:
        session = open_session(plugins=plugins, stages=stages or [], sets=sets or [], config_path=config)
    orch = Orchestrator(session.pipeline())
    rec = _recorder(orch, record_dir)
    todo = list(range(n)) if indices is None else list(indices)
    rows: list[dict[str, Any]] = []
    fh = jsonl.open("w") if jsonl else None
    try:
        orch.setup(seed=seed)
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(todo), desc="episodes", unit="ep")
        for i in todo:
            row = run_one_episode(plugins, i, seed, orch=orch, recorder=rec,
                                  instruction=instructions[i] if instructions else None)
            rows.append(row)
            if fh:
                fh.write(json.dumps(row) + "\n")
                fh.flush()
            if on_row is not None:
                on_row(row)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(success=f"{sum(r['success'] for r in rows) / len(rows):.3f}")
        if bar is not None:
            bar.close()
    finally:
        orch.close()
        if fh:
            fh.close()
    return rows


_LOCAL_ORCH: list[Orchestrator] = []
"""The orchestrator of a local worker process (``--workers N`` without Ray)."""


def share_cores(workers: int) -> int:
    """Intra-op threads for each of ``workers`` processes on this machine's cores (at least 1),
    applied to this process (OpenMP/MKL variables and torch): several processes each running
    torch's default of one thread per core oversubscribe the cores and run many times slower
    (``benchmarks/bench_workers.py``)."""
    import os

    n = max((os.cpu_count() or 1) // max(int(workers), 1), 1)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(n)
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency; a stripped install still runs
        return n
    torch.set_num_threads(n)
    return n


def _local_init(plugins: str | None, stages: list[str], sets: list[str], config: str | None, seed: int,
                workers: int = 1) -> None:
    from cell.core.logs import configure_logging
    configure_logging(level="error")
    share_cores(workers)
    session = open_session(plugins=plugins, stages=stages, sets=sets, config_path=config)
    orch = Orchestrator(session.pipeline())
    orch.setup(seed=seed)
    _LOCAL_ORCH.append(orch)


def _local_job(job: tuple) -> dict[str, Any]:
    plugins, seed, index, instruction = job
    return run_one_episode(plugins, index, seed, orch=_LOCAL_ORCH[0], instruction=instruction)


def run_episodes_parallel(plugins: str | None, n: int, seed: int, workers: int, *, stages: list[str] | None = None,
                          sets: list[str] | None = None, config: str | None = None, progress: bool = True,
                          instructions: list[str] | None = None, indices: list[int] | None = None,
                          on_row: Any = None) -> list[dict[str, Any]]:
    """:func:`run_episodes` on ``workers`` local processes (no Ray): each builds its own cell
    once and runs episodes as they are handed out; rows come back as they finish (``on_row``)
    and are returned in episode order. Episodes are pure functions of their seed, so the rows
    equal a one-process run's, wall times aside."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    todo = list(range(n)) if indices is None else list(indices)
    ctx = mp.get_context("spawn")
    rows: dict[int, dict[str, Any]] = {}
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), desc=f"episodes ({workers} processes)", unit="ep")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_local_init,
                             initargs=(plugins, list(stages or []), list(sets or []), config, int(seed), int(workers))) as pool:
        futs = {pool.submit(_local_job, (plugins, int(seed), i, instructions[i] if instructions else None)): i
                for i in todo}
        try:
            for f in as_completed(futs):
                row = f.result()
                rows[futs[f]] = row
                if on_row is not None:
                    on_row(row)
                if bar is not None:
                    bar.update(1)
        except BaseException:
            for f in futs:
                f.cancel()
            # an interrupt: do not wait for the episodes in progress (their rows would be thrown
            # away); the executor has no public way to stop its workers
            for proc in list(getattr(pool, "_processes", {}).values()):
                proc.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        finally:
            if bar is not None:
                bar.close()
    return [rows[i] for i in sorted(rows)]


_WORKER_CACHE: dict[tuple, tuple[Orchestrator, Any]] = {}
"""Per-process orchestrators of the Ray episode tasks, by (plugins, stages, sets, config)."""


def run_one_episode(plugins: str | None, index: int, seed: int, *, stages: list[str] | None = None,
                    sets: list[str] | None = None, config: str | None = None,
                    orch: Orchestrator | None = None, recorder: Any = None,
                    instruction: str | None = None) -> dict[str, Any]:
    """Episode ``index`` of an evaluation starting at ``seed``: seed ``seed + index``, target
    type ``BLOCK_TYPES[index mod 7]``; its JSONL row. ``instruction``: said instead of the
    scene's own. A pure function of its arguments (the scene, instruction and everything after
    follow from the seed), so a retried or remote run gives the same row as the local one,
    wall times aside."""
    own = orch is None
    if orch is None:
        session = open_session(plugins=plugins, stages=stages or [], sets=sets or [], config_path=config)
        orch = Orchestrator(session.pipeline())
        orch.setup(seed=seed)
    try:
        ttype = BLOCK_TYPES[index % len(BLOCK_TYPES)]
        if orch.p.oracle is not None and not orch.p.oracle.choose_target_type(ttype):
            log.warning("the oracle cannot choose the target type; the scene's own is used", wanted=ttype)
        if recorder is not None:
            recorder.path = recorder.path.with_name(f"episode_{seed + index:05d}.mp4")
        t0 = time.perf_counter()
        res = orch.run_episode(seed=seed + index, instruction=instruction)
        tt, bt = _task_types(orch)
        row = episode_row(res, tt or ttype, bt)
        row["wall_s"] = round(time.perf_counter() - t0, 3)
        return config_to_jsonable(row)
    finally:
        if own:
            orch.close()


def _ray_episode_job(job: tuple) -> dict[str, Any]:
    """One Ray task: an episode, on an orchestrator kept for the life of the worker process."""
    plugins, stages, sets, config, seed, index = job[:6]
    record_dir = job[6] if len(job) > 6 else None
    instruction = job[7] if len(job) > 7 else None
    key = (plugins, tuple(stages or ()), tuple(sets or ()), config, seed, record_dir)
    cached = _WORKER_CACHE.get(key)
    if cached is None:
        session = open_session(plugins=plugins, stages=stages or [], sets=sets or [], config_path=config)
        orch = Orchestrator(session.pipeline())
        orch.setup(seed=seed)
        cached = _WORKER_CACHE[key] = (orch, _recorder(orch, record_dir))
    return run_one_episode(plugins, index, seed, orch=cached[0], recorder=cached[1], instruction=instruction)


def run_episodes_ray(plugins: str | None, n: int, seed: int, *, stages: list[str] | None = None,
                     sets: list[str] | None = None, config: str | None = None, progress: bool = True,
                     jsonl: Path | None = None, address: str | None = None, workers: int | None = None,
                     max_retries: int = 3, record_dir: Path | None = None,
                     instructions: list[str] | None = None, indices: list[int] | None = None,
                     on_row: Any = None) -> list[dict[str, Any]]:
    """:func:`run_episodes` with one Ray task per episode (``address``: a cluster, else a local
    Ray with ``workers`` CPUs). A task whose worker dies is retried (episodes are pure
    functions of their seed: nothing is lost or duplicated). Rows come back in episode order;
    ``jsonl`` gets each row as it finishes and is rewritten in order at the end."""
    from cell.core.distributed.ray_exec import run_on_ray

    # fail fast on a bad plugin list / config here, not in every task
    open_session(plugins=plugins, stages=stages or [], sets=sets or [], config_path=config)
    rd = str(Path(record_dir).resolve()) if record_dir is not None else None   # shared storage on a cluster
    todo = list(range(n)) if indices is None else list(indices)
    jobs = [(plugins, list(stages or []), list(sets or []), config, int(seed), i, rd,
             instructions[i] if instructions else None) for i in todo]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), desc="episodes (ray)", unit="ep")
    fh = jsonl.open("w") if jsonl else None
    done: list[dict[str, Any]] = []

    def on_result(_i: int, row: dict[str, Any]) -> None:
        done.append(row)
        if on_row is not None:
            on_row(row)
        if fh:
            fh.write(json.dumps(row) + "\n")
            fh.flush()
        if bar is not None:
            bar.update(1)
            bar.set_postfix(success=f"{sum(r['success'] for r in done) / len(done):.3f}")

    try:
        rows = run_on_ray(_ray_episode_job, jobs, address=address, num_cpus=workers, max_retries=max_retries,
                          on_result=on_result)
    finally:
        if bar is not None:
            bar.close()
        if fh:
            fh.close()
    if jsonl:
        jsonl.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return rows


def read_instructions(path: Path, seed: int, n: int) -> list[str]:
    """The instruction of each episode ``seed`` … ``seed + n − 1`` from a JSONL file of
    ``{"scene": seed, "instruction": text}`` lines (other keys ignored). Raises
    :class:`UsageError` for an unreadable file or a scene without an instruction."""
    by_scene: dict[int, str] = {}
    try:
        for k, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            d = json.loads(line)
            if not isinstance(d, dict) or not isinstance(d.get("instruction"), str) or not isinstance(d.get("scene"), int):
                raise UsageError(f"{path}:{k}: each line needs an integer 'scene' and a string 'instruction'")
            by_scene[d["scene"]] = d["instruction"]
    except OSError as exc:
        raise UsageError(f"cannot read --instructions {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise UsageError(f"--instructions {path} is not JSON lines: {exc}") from None
    missing = [s for s in range(seed, seed + n) if s not in by_scene]
    if missing:
        raise UsageError(f"--instructions {path} has no instruction for scene {missing[0]} "
                         f"({len(missing)} of the {n} episodes' scenes are missing)")
    return [by_scene[s] for s in range(seed, seed + n)]


def cmd_eval_episodes(args: argparse.Namespace) -> int:
    """Run the evaluation into its folder (append-only, resumable; see :mod:`.run_folder`)."""
    import hashlib

    from cell.core.cli.run_folder import RunFolder

    if args.episodes < 1:
        raise UsageError("--episodes must be ≥ 1")
    if args.workers is not None and args.workers < 1:
        raise UsageError("--workers must be ≥ 1")
    plugins = args.plugins or getattr(args, "global_plugins", None)
    said = read_instructions(args.instructions, args.seed, args.episodes) if args.instructions else None
    try:
        session = open_session(plugins=plugins, stages=args.stage or [], sets=args.sets or [],
                               config_path=args.config)  # a bad plugin list fails before the folder is touched
    except CellError as exc:
        err(str(exc))
        return 2
    spec = {"command": "eval episodes", "plugins": plugins, "episodes": args.episodes, "seed": args.seed,
            "stages": list(args.stage or []), "sets": list(args.sets or []), "config": args.config,
            "instructions": hashlib.sha256("\n".join(said).encode()).hexdigest() if said else None}
    folder = RunFolder(args.out, spec, resume=args.resume, force=args.force, summarize=summarize)
    if folder.moved_to is not None:
        say(f"the previous run was moved to {folder.moved_to}")
    done = folder.done_seeds()
    todo = [i for i in range(args.episodes) if args.seed + i not in done]
    if done:
        say(f"resuming: {args.episodes - len(todo)} of {args.episodes} episodes already in {args.out}")
    def add(row: dict[str, Any]) -> None:
        if row.get("setup_failed"):  # not an episode, and every one would fail the same way: stop, naming the cause
            raise CellError(f"the {row.get('failure_stage')} stage could not be set up: {row.get('error')}")
        folder.add(row)

    common = dict(stages=args.stage, sets=args.sets, config=args.config, progress=not args.no_progress,
                  instructions=said, indices=todo, on_row=add)
    try:
        if not todo:
            pass
        elif args.executor == "ray":
            run_episodes_ray(plugins, args.episodes, args.seed, address=args.address, workers=args.workers,
                             record_dir=args.record_dir, **common)
        elif args.workers and args.workers > 1:
            if args.record_dir is not None:
                raise UsageError("--record-dir records from one process: leave out --workers or use --executor ray")
            run_episodes_parallel(plugins, args.episodes, args.seed, args.workers, **common)
        else:
            run_episodes(plugins, args.episodes, args.seed, record_dir=args.record_dir, session=session, **common)
    except KeyboardInterrupt:
        folder.close()
        err(f"interrupted: {len(folder.rows)} of {args.episodes} episodes are in {args.out} "
            f"(summary.json matches them); --resume continues")
        return 130
    except CellError as exc:
        folder.close()
        err(str(exc))
        return 2
    rows = folder.finish(order=lambda r: int(r["seed"]))
    summary = summarize(rows)
    plot_summary(summary, Path(args.out) / "summary.png")
    if args.json:
        emit_json(summary)
    else:
        for line in table_lines(summary):
            say(line)
    return 0

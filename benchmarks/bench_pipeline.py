"""The full learned pipeline over N episodes, with every failure attributed to a stage by
swapping oracle plugins in stage by stage (the paper's failure analysis, §IV-E).

    python benchmarks/bench_pipeline.py --episodes 140 --out runs/pipeline140 [--executor ray --workers 2]

Runs ``cell eval episodes`` with the same seeds for

* ``learned``: mdetr, lanpose, pybullet (the system);
* ``oracle-grounding``: oracle-grounding, lanpose, pybullet (perfect boxes);
* ``oracle-pose``: mdetr, oracle-pose, pybullet (perfect poses);
* ``oracle``: oracle-grounding, oracle-pose, pybullet (grasp, motion and execution alone).

A failure of ``learned`` is attributed to **grounding** when the system grounded the wrong
blocks (or refused), else to **pose** when the same seed succeeds with oracle poses, else to the
stage the episode itself reports (grasp, motion, execution). Prints one JSON object: success
rates per configuration and per block type, and the attribution table. ``--set`` values are
passed to every run (e.g. ``--set mdetr.ambiguity_ratio=2``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

CONFIGS = {
    "learned": "mdetr,lanpose,pybullet",
    "oracle-grounding": "oracle-grounding,lanpose,pybullet",
    "oracle-pose": "mdetr,oracle-pose,pybullet",
    "oracle": "oracle-grounding,oracle-pose,pybullet",
}


def run_config(name: str, plugins: str, args: argparse.Namespace) -> list[dict]:
    out = Path(args.out) / name
    done = out / "episodes.jsonl"
    if name in args.reuse and done.exists():
        rows = [json.loads(line) for line in done.read_text().splitlines() if line.strip()]
        if len(rows) == args.episodes and {r["seed"] for r in rows} == set(range(args.seed, args.seed + args.episodes)):
            sys.stderr.write(f"{name}: reused {done} ({sum(r['success'] for r in rows)}/{len(rows)})\n")
            return rows
        raise SystemExit(f"{name}: {done} does not hold episodes {args.seed}..{args.seed + args.episodes - 1}")
    cmd = [sys.executable, "-m", "cell.core.cli.main", "--plugins", plugins, "eval", "episodes",
           "--episodes", str(args.episodes), "--seed", str(args.seed), "--out", str(out), "--no-progress",
           "--executor", args.executor]
    if args.executor == "ray" and args.workers:
        cmd += ["--workers", str(args.workers)]
    for s in args.set:
        cmd += ["--set", s]
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        sys.stderr.write(proc.stderr[-4000:])
        raise SystemExit(f"{name}: cell eval episodes exited {proc.returncode}")
    rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines() if line.strip()]
    sys.stderr.write(f"{name}: {sum(r['success'] for r in rows)}/{len(rows)} in {time.perf_counter() - t:.0f} s\n")
    return rows


def attribute(learned: list[dict], oracle_pose: dict[int, dict] | None) -> dict[int, str]:
    """seed → stage blamed for each failed ``learned`` episode."""
    blame: dict[int, str] = {}
    for r in learned:
        if r["success"]:
            continue
        if r["grounded"] is False or r["failure_stage"] == "grounding":
            blame[r["seed"]] = "grounding"
        elif oracle_pose is not None and oracle_pose.get(r["seed"], {}).get("success"):
            blame[r["seed"]] = "pose"
        else:
            stage = str(r["failure_stage"] or "execution")
            blame[r["seed"]] = {"verify": "execution", "execute": "execution"}.get(stage, stage)
    return blame


def per_block(rows: list[dict]) -> dict[str, float]:
    out: dict[str, list[int]] = {}
    for r in rows:
        out.setdefault(str(r["target_type"]), []).append(int(r["success"]))
    return {k: round(100.0 * sum(v) / len(v), 1) for k, v in out.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=140)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--configs", default=",".join(CONFIGS), help="subset of " + ", ".join(CONFIGS))
    ap.add_argument("--executor", choices=["local", "ray"], default="local")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--reuse", default="", type=lambda v: [x for x in v.split(",") if x],
                    help="configs whose OUT/<config>/episodes.jsonl (same seeds) is taken as it is, not rerun")
    args = ap.parse_args()
    names = [n for n in args.configs.split(",") if n]
    unknown = [n for n in names if n not in CONFIGS]
    if unknown:
        ap.error(f"unknown configs {unknown}")
    runs = {n: run_config(n, CONFIGS[n], args) for n in names}
    res: dict = {"episodes": args.episodes, "seed": args.seed, "sets": args.set,
                 "success_rate": {n: round(100.0 * sum(r["success"] for r in rows) / len(rows), 1) for n, rows in runs.items()},
                 "per_block": {n: per_block(rows) for n, rows in runs.items()}}
    if "learned" in runs:
        op = {r["seed"]: r for r in runs["oracle-pose"]} if "oracle-pose" in runs else None
        blame = attribute(runs["learned"], op)
        counts: dict[str, int] = {}
        for s in blame.values():
            counts[s] = counts.get(s, 0) + 1
        res["failures"] = len(blame)
        res["attribution"] = counts
        res["grounding_rate_learned"] = round(100.0 * sum(bool(r["grounded"]) for r in runs["learned"]) / len(runs["learned"]), 1)
        res["failed_seeds"] = blame
    sys.stdout.write(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

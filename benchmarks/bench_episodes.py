"""Episode benchmark: the oracle-perception evaluation (success rate over balanced episodes,
Table III layout), median whole headless episode wall time and median planning time
(grasp + motion stages) per episode.

    python benchmarks/bench_episodes.py [--episodes 140] [--seed 0] [--out DIR]
    python benchmarks/bench_episodes.py --from-jsonl DIR/episodes.jsonl   # summarise a finished run
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cell.core.cli.eval_cmd import run_episodes, summarize, table_lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=140)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plugins", default="oracle-grounding,oracle-pose,pybullet")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_episodes"))
    ap.add_argument("--from-jsonl", type=Path, default=None)
    args = ap.parse_args()
    if args.from_jsonl:
        rows = [json.loads(line) for line in args.from_jsonl.read_text().splitlines() if line.strip()]
    else:
        args.out.mkdir(parents=True, exist_ok=True)
        rows = run_episodes(args.plugins, args.episodes, args.seed, jsonl=args.out / "episodes.jsonl")
    s = summarize(rows)
    for line in table_lines(s):
        print(line)
    plan = np.array([r["stages"].get("grasp", 0.0) + r["stages"].get("motion", 0.0) for r in rows if "motion" in r["stages"]])
    wall = np.array([r["wall_s"] for r in rows if "wall_s" in r])
    print(f"episodes {len(rows)}: success {100 * s['success_rate']:.1f} %")
    print(f"planning (grasp + motion) per episode: median {1000 * np.median(plan):.1f} ms, p90 {1000 * np.percentile(plan, 90):.1f} ms")
    if wall.size:
        print(f"whole headless episode wall time: median {np.median(wall):.2f} s, p90 {np.percentile(wall, 90):.2f} s")


if __name__ == "__main__":
    main()

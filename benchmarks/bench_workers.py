"""Episodes on local worker processes, side by side: each worker's torch threads shared out over
the cores (what ``cell eval episodes --workers N`` does, :func:`cell.core.cli.eval_cmd.share_cores`)
against each worker keeping torch's default of one thread per core; same episodes, one run.

    python benchmarks/bench_workers.py [--episodes 16] [--workers 2] [--plugins mdetr,lanpose,pybullet]

Prints one JSON object: per variant the total wall time, the median episode wall time and the
median grounding and pose step times (s), and whether the rows agree (they must: an episode is a
pure function of its seed).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np


def _run(plugins: str, n: int, workers: int, threads_for: int) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    from cell.core.cli.eval_cmd import _local_init, _local_job

    ctx = mp.get_context("spawn")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_local_init,
                             initargs=(plugins, [], [], None, 0, threads_for)) as pool:
        rows = list(pool.map(_local_job, [(plugins, 0, i, None) for i in range(n)]))
    wall = time.perf_counter() - t0

    def med(key: str) -> float:
        return round(float(np.median([r["stages"].get(key, 0.0) for r in rows])), 3)

    return {"total_s": round(wall, 1), "episode_median_s": round(float(np.median([r["wall_s"] for r in rows])), 2),
            "grounding_median_s": med("grounding"), "pose_median_s": med("pose"),
            "success": sum(r["success"] for r in rows)}, rows


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--plugins", default="mdetr,lanpose,pybullet")
    args = ap.parse_args()
    shared, a = _run(args.plugins, args.episodes, args.workers, args.workers)
    default, b = _run(args.plugins, args.episodes, args.workers, 1)
    same = [(r["success"], r["assembly_error_mm"]) for r in a] == [(r["success"], r["assembly_error_mm"]) for r in b]
    sys.stdout.write(json.dumps({"episodes": args.episodes, "workers": args.workers,
                                 "threads shared out (shipped)": shared, "torch default threads": default,
                                 "rows agree": same}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

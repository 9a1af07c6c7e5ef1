"""Table II side by side: the pose stage as shipped, its network alone, and the paper, on one
dataset, in one run.

    python benchmarks/bench_table2.py --data data/val --out runs/table2 [--variants system,network-action,network]

Each row is one ``cell eval pose --plugins lanpose`` run with ground-truth boxes (the paper's
Table II protocol); its JSON is kept in ``--out``. Rows:

* ``system``: the stage as shipped (RGB-D: depth refinement, support plane, model fit; catalogue
  snapping with the action the instruction reader reads, which is what the mdetr grounder
  passes on);
* ``network-action``: as ``system``, but no action is passed: the snap candidates come from
  LanPose's own action head;
* ``network``: the network alone, the paper's setting (``--network-only``: RGB only, the
  regressed poses, no catalogue).

Prints one JSON object: per row and pose kind (object / assembly) the mean ADD(-S) at
0.02d / 0.05d / 0.1d, 2°2cm and 5°5cm, next to the paper's 0.1d (98.09 / 93.55), and the row's
wall time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

PAPER = {"object": 98.09, "assembly": 93.55}
VARIANTS = {
    "system": ["--read-action"],
    "network-action": [],
    "network": ["--network-only"],
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--variants", default=",".join(VARIANTS), help="subset of " + ", ".join(VARIANTS))
    ap.add_argument("--weights", default="", help="LanPose weights (default: the shipped ones)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-images", type=int, default=0)
    ap.add_argument("--reuse", action="store_true", help="keep a variant's JSON already in --out")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    table: dict[str, dict] = {}
    for name in [v for v in args.variants.split(",") if v]:
        if name not in VARIANTS:
            raise SystemExit(f"unknown variant {name!r}; choose from {', '.join(VARIANTS)}")
        path = args.out / f"{name}.json"
        t = time.perf_counter()
        if not (args.reuse and path.exists()):
            cmd = [sys.executable, "-m", "cell.core.cli.main", "--plugins", "lanpose", "eval", "pose",
                   "--data", str(args.data), "--json", "--no-progress", "--threads", str(args.threads), *VARIANTS[name]]
            if args.weights:
                cmd += ["--weights", args.weights]
            if args.max_images:
                cmd += ["--max-images", str(args.max_images)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                sys.stderr.write(proc.stderr[-3000:])
                raise SystemExit(f"{name}: cell eval pose exited {proc.returncode}")
            path.write_text(proc.stdout)
        res = json.loads(path.read_text())
        row = {kind: {**res[kind]["mean"], "paper_add_0.1d": PAPER[kind]} for kind in ("object", "assembly")}
        row["images"], row["failures"], row["seconds"] = res["images"], res["failures"], round(time.perf_counter() - t, 1)
        table[name] = row
        sys.stderr.write(f"{name}: object {row['object']['add_0.1d']:.2f}  assembly {row['assembly']['add_0.1d']:.2f}"
                         f"  ({row['seconds']:.0f} s)\n")
    print(json.dumps({"data": str(args.data), "variants": table}, indent=1))


if __name__ == "__main__":
    main()

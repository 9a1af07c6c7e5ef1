"""Table IV of the paper, the LanPose language-branch ablations, trained and measured side by side:
cross-attention fusion with the absolute assembly pose (the paper's model), concatenated fusion
(pooled text broadcast onto the geometric maps), and the relative parameterisation (ΔP composed
with the estimated base pose). Every variant trains its language branch afresh on the same
geometry branch (the shipped weights' stages 1, frozen) for the same number of stage-2 steps on
the same data and seed, then Table II is measured for the network alone (``--network-only``: RGB,
regressed, no catalogue), the setting the paper's Table IV uses.

    python benchmarks/bench_table4.py --data data/train,data/train_d435i --val data/val --steps 1500 \
        [--out runs/table4] [--cache runs/lanpose_mix/.lanpose-cache] [--parallel 3]

Trainings and evaluations that finished are reused by a rerun (``--out`` keeps them). Prints one
JSON object: per variant the training command, its wall time and the assembly ADD(-S) at 0.02d /
0.05d / 0.1d and 2°2cm / 5°5cm (the object pose is the shared geometry branch's, the same in
every row, and is printed once).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

SHIPPED = Path(__file__).resolve().parents[1] / "plugins" / "pose" / "lanpose" / "weights" / "lanpose.safetensors"
VARIANTS: dict[str, list[str]] = {
    "cross_attention, absolute (paper)": [],
    "concat, absolute": ["--fusion", "concat"],
    "cross_attention, relative": ["--assembly-param", "relative"],
}
COLUMNS = ("add_0.02d", "add_0.05d", "add_0.1d", "deg2cm2", "deg5cm5")


def _slug(name: str) -> str:
    return name.split(" (")[0].replace(", ", "_")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="training data folder(s), comma-separated")
    ap.add_argument("--val", required=True, type=Path, help="validation data folder (never trained on)")
    ap.add_argument("--steps", type=int, default=1500, help="stage-2 steps of every variant")
    ap.add_argument("--out", type=Path, default=Path("runs/table4"))
    ap.add_argument("--cache", type=Path, default=None, help="LanPose ROI cache folder (shared by the variants)")
    ap.add_argument("--init", type=Path, default=SHIPPED, help="weights whose geometry branch every variant shares")
    ap.add_argument("--parallel", type=int, default=3, help="trainings at once (one torch thread each)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    cache = a.cache or a.out / ".lanpose-cache"
    jobs: dict[str, list[str]] = {}
    for name, extra in VARIANTS.items():
        w = a.out / f"{_slug(name)}.safetensors"
        jobs[name] = [sys.executable, "-m", "cell.core.cli.main", "train", "pose", "--data", a.data, "--out", str(w),
                      "--init", str(a.init), "--fresh-language", "--stages", "2", "--stage2-steps", str(a.steps),
                      "--threads", "1", "--seed", str(a.seed), "--cache", str(cache), "--no-progress", *extra]
    todo = [n for n in jobs if not (a.out / f"{_slug(n)}.safetensors").exists()]
    t0: dict[str, float] = {}
    wall: dict[str, float] = {}
    running: dict[str, subprocess.Popen] = {}
    while todo or running:
        while todo and len(running) < a.parallel:
            n = todo.pop(0)
            log = open(a.out / f"{_slug(n)}.log", "w")
            running[n] = subprocess.Popen(jobs[n], stdout=log, stderr=subprocess.STDOUT)
            t0[n] = time.perf_counter()
        for n, p in list(running.items()):
            if p.poll() is not None:
                if p.returncode != 0:
                    sys.stderr.write(f"training {n} failed: see {a.out / (_slug(n) + '.log')}\n")
                    return 1
                wall[n] = round(time.perf_counter() - t0[n], 1)
                del running[n]
        time.sleep(2)
    result: dict[str, Any] = {"data": a.data, "val": str(a.val), "steps": a.steps, "init": str(a.init), "rows": {}}
    for name in VARIANTS:
        w = a.out / f"{_slug(name)}.safetensors"
        ev = a.out / f"{_slug(name)}.table2.json"
        if not ev.exists():
            r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "eval", "pose", "--plugins", "lanpose",
                                "--data", str(a.val), "--network-only", "--json", "--weights", str(w), "--no-progress"],
                               capture_output=True, text=True)
            if r.returncode != 0:
                sys.stderr.write(r.stderr[-3000:])
                return 1
            ev.write_text(r.stdout)
        m = json.loads(ev.read_text())
        result["rows"][name] = {"command": " ".join(["cell", *jobs[name][3:]]), "train_wall_s": wall.get(name),
                                "assembly": {c: m["assembly"]["mean"].get(c) for c in COLUMNS}}
        result.setdefault("object", {c: m["object"]["mean"].get(c) for c in COLUMNS})
    sys.stdout.write(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Episodes with photoreal captures beside the same episodes with rasterised ones: the same seeds,
the same plugins, the camera's images made by Cycles (``--set pybullet.renderer=blender``) or by
PyBullet's TinyRenderer; the closest thing to a sim-to-real test of the whole pipeline here.

    python benchmarks/bench_photoreal_episodes.py [--episodes 20] [--seed 0] [--plugins mdetr,lanpose,pybullet]
        [--out runs/photoreal_episodes] [--set pybullet.sensor=d435i]

Each variant is a ``cell eval episodes`` run folder under ``--out`` (``raster/``, ``photoreal/``);
a rerun resumes them. Prints one JSON object: per variant the success and grounding rates, the
failures by stage with each failed seed's error, how often a later survey view was needed, and
the median capture time per episode (s).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

VARIANTS = {"raster": [], "photoreal": ["--set", "pybullet.renderer=blender", "--set", "pybullet.blender_threads=1"]}


def _rows(folder: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (folder / "episodes.jsonl").read_text().splitlines() if line.strip()]


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The run's summary (:func:`cell.core.cli.eval_cmd.summarize`) with each failed seed's error
    and the median capture time per episode."""
    from cell.core.cli.eval_cmd import summarize

    s = summarize(rows)
    failures: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if not r["success"]:
            failures.setdefault(r.get("failure_stage") or "?", []).append(
                {"seed": r["seed"], "target": r["target_type"], "action": r["action"], "grounded": r.get("grounded"),
                 "error": (r.get("error") or "")[:160]})
    return {"episodes": s["episodes"], "success_rate": round(s["success_rate"], 4),
            "grounding_rate": round(s["grounding_rate"], 4),
            "later_view_needed": round(s["survey"]["needed_a_later_view"], 4) if s.get("survey") else None,
            "capture_median_s": round(float(np.median([r["stages"].get("capture", 0.0) for r in rows])), 2),
            "failures": failures}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plugins", default="mdetr,lanpose,pybullet")
    ap.add_argument("--out", type=Path, default=Path("runs/photoreal_episodes"))
    ap.add_argument("--set", dest="sets", action="append", default=[], help="extra --set for both variants")
    a = ap.parse_args()
    result: dict[str, Any] = {"episodes": a.episodes, "seed": a.seed, "plugins": a.plugins, "sets": a.sets}
    for name, extra in VARIANTS.items():
        folder = a.out / name
        cmd = [sys.executable, "-m", "cell.core.cli.main", "eval", "episodes", "--plugins", a.plugins,
               "--episodes", str(a.episodes), "--seed", str(a.seed), "--out", str(folder), "--no-progress",
               *extra, *[x for s in a.sets for x in ("--set", s)]]
        if (folder / "run.json").exists():
            cmd.append("--resume")
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            sys.stderr.write(r.stderr[-3000:])
            return r.returncode
        result[name] = _summary(_rows(folder))
    sys.stdout.write(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

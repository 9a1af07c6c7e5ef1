"""Table I and Table II on photoreal images beside the same scenes rasterised: two datagen folders
with the same seed, size and settings but ``--renderer blender`` and the TinyRenderer (their
annotations are byte-identical), every figure measured on both with the shipped weights.

    cell datagen --out data/val_photoreal --images 300 --split val --seed 4242 --shard-size 10 --renderer blender
    cell datagen --out data/val_photoreal_raster --images 300 --split val --seed 4242 --shard-size 10
    python benchmarks/bench_cross_renderer.py --photoreal data/val_photoreal --raster data/val_photoreal_raster \
        [--out runs/cross_renderer]

Rows per folder: Table I through ``ground`` (RGB-D, absent referents too: ``cell eval grounding
--absent``) and for the network alone (``--network-only``); Table II for the system with the
instruction reader's action (``cell eval pose --read-action``) and for the network alone
(``--network-only``). Each evaluation's JSON is kept in ``--out`` and reused by a rerun. Prints
one JSON object with both folders' figures side by side and the paper's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

PAPER = {"grounding": {"AP": 0.794, "AP50": 0.990}, "pose": {"object": 98.09, "assembly": 93.55}}
EVALS: dict[str, list[str]] = {
    "grounding": ["eval", "grounding", "--plugins", "mdetr", "--absent", "--json"],
    "grounding_network": ["eval", "grounding", "--plugins", "mdetr", "--network-only", "--json"],
    "pose": ["eval", "pose", "--plugins", "lanpose", "--read-action", "--json", "--no-progress"],
    "pose_network": ["eval", "pose", "--plugins", "lanpose", "--network-only", "--json", "--no-progress"],
}
GROUNDING_KEYS = ("AP", "AP50", "AP75", "p_at_1_target", "p_at_1_base", "refused", "absent_refused", "n_images")


def _eval(kind: str, data: Path, out: Path) -> dict[str, Any]:
    path = out / f"{data.name}.{kind}.json"
    if not path.exists():
        r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", *EVALS[kind], "--data", str(data)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise SystemExit(f"{kind} on {data} failed:\n{r.stderr[-3000:]}")
        path.write_text(r.stdout)
    return json.loads(path.read_text())


def _figures(kind: str, m: dict[str, Any]) -> dict[str, Any]:
    if kind.startswith("grounding"):
        return {k: m[k] for k in GROUNDING_KEYS if k in m}
    return {"images": m.get("images"), "failures": m.get("failures"),
            **{p: m[p]["mean"] for p in ("object", "assembly")}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--photoreal", type=Path, required=True)
    ap.add_argument("--raster", type=Path, required=True)
    ap.add_argument("--out", type=Path, default=Path("runs/cross_renderer"))
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {"photoreal": str(a.photoreal), "raster": str(a.raster), "paper": PAPER, "rows": {}}
    for kind in EVALS:
        result["rows"][kind] = {name: _figures(kind, _eval(kind, data, a.out))
                                for name, data in (("raster", a.raster), ("photoreal", a.photoreal))}
    sys.stdout.write(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

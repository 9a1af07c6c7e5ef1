"""Model fit sampling, side by side: the pose stage as shipped (catalogue surface sampled at a
fixed spacing, :data:`cell.core.depth.fit.PlanarFitConfig.sample_spacing`, pairs trimmed no
closer than ``min_trim`` = 3 mm) against the same stage with the earlier rule (3,000 samples per
block whatever its size, trimmed no closer than 1 mm) and with the spacing alone (1 mm trim
floor), on one dataset, in one run, through ``estimate`` with ground-truth boxes and the
reader's action (Table II's system row).

    python benchmarks/bench_model_fit.py --data data/val_d435i [--max-images 300]

A sparse sampling adds its own spacing to every point's distance, more for a large block (a
hole block's 3,000 samples lie 2.5 mm apart, a peg's 1.1 mm), so the fit's residual test
rejects good fits of the large blocks and the network's pose is kept; with the spacing removed
the median distance shrinks, and a 1 mm trim floor then drops the pairs of a start a few
millimetres off. Prints one JSON object:
per variant the mean ADD(-S) 0.02d / 0.1d and 2°2cm of object and assembly poses, the 0.02d of
the hole and slot blocks, and the share of fits kept.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any


def _run(data: Path, max_images: int, fixed: bool, min_trim: float | None = None) -> dict[str, Any]:
    import dataclasses

    import structlog

    import cell.core.depth.fit as fit
    from cell.core.evaluation.pose import evaluate
    from cell.core.session import open_session
    from cell.core.stages import StageContext

    kept = {"fit": 0, "rejected": 0}

    def count(logger: Any, name: str, event: dict[str, Any]) -> dict[str, Any]:
        if event.get("event") == "model fit":
            kept["fit"] += 1
        elif event.get("event") == "model fit rejected":
            kept["rejected"] += 1
        raise structlog.DropEvent

    structlog.configure(processors=[count], wrapper_class=structlog.make_filtering_bound_logger(0))
    original, original_cfg = fit.samples_for, fit.PlanarFitConfig
    if fixed:
        fit.samples_for = lambda block_type, spacing: 3000  # type: ignore[assignment]
    if min_trim is not None:
        fields = {f.name: f.default for f in dataclasses.fields(original_cfg)}
        fit.PlanarFitConfig = dataclasses.make_dataclass(  # type: ignore[misc]
            "PlanarFitConfig", [(n, type(v), dataclasses.field(default=min_trim if n == "min_trim" else v))
                                for n, v in fields.items()], frozen=True)
    fit._surface_tree.cache_clear()
    try:
        session = open_session(plugins="lanpose", needed=["pose"])
        entry = session.entries["pose"]
        est = entry.create(session.stage_configs.get("pose"))
        est.setup(StageContext(plugin=entry.plugin))
        t0 = time.perf_counter()
        res = evaluate(data, est, max_images=max_images, progress=True, read_action=True)
        est.close()
    finally:
        fit.samples_for, fit.PlanarFitConfig = original, original_cfg  # type: ignore[misc]
        fit._surface_tree.cache_clear()
    o, a = res["object"], res["assembly"]
    n = kept["fit"] + kept["rejected"]
    return {"object": {k: o["mean"][k] for k in ("add_0.02d", "add_0.1d", "deg2cm2")},
            "assembly": {k: a["mean"][k] for k in ("add_0.02d", "add_0.1d", "deg2cm2")},
            "object_0.02d_hole_slot": {t: o["per_block"][t]["add_0.02d"] for t in ("hole_block", "slot_block")},
            "fits_kept": round(kept["fit"] / max(n, 1), 4), "fits": n,
            "images": res["images"], "seconds": round(time.perf_counter() - t0, 1)}


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--max-images", type=int, default=300)
    args = ap.parse_args()
    out = {"data": str(args.data),
           "shipped (0.7 mm spacing, 3 mm trim floor)": _run(args.data, args.max_images, fixed=False),
           "earlier (3000 samples, 1 mm trim floor)": _run(args.data, args.max_images, fixed=True, min_trim=0.001),
           "0.7 mm spacing, 1 mm trim floor": _run(args.data, args.max_images, fixed=False, min_trim=0.001)}
    sys.stdout.write(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Does the language decide the assembly? Table II's assembly pose (ground-truth boxes) with the
outputs that read the instruction replaced by random numbers, side by side with the pose stage
as shipped.

    python benchmarks/bench_language_decides.py --data data/val [--images 300] [--out FILE]

Rows (each through ``estimate`` or ``estimate_network`` of the shipped ``lanpose`` stage, on
the same images; the object poses do not read the instruction and are reported as a control):

* ``reader``: the system as the mdetr grounder drives it: the action the learned instruction
  reader reads is passed on, and the catalogue entry of that action is snapped to;
* ``reader, randomised``: the reader's action replaced by a uniformly random one of the seven;
* ``action head``: no action passed; LanPose's own action head (reading the instruction's token
  features) picks the catalogue entry;
* ``action head, randomised``: the action head's probabilities replaced by random ones;
* ``action head, regressed assembly randomised``: the language branch's regressed assembly pose
  replaced by a random pose (random rotation, position within 10 cm of the base), the action
  head left as it is: shows which of the two language outputs picks the entry;
* ``network alone`` and ``network alone, language branch randomised``: the regressed assembly
  pose of the paper's setting (RGB, no catalogue), as trained and randomised.

If the language decides, the randomised rows collapse. Prints one JSON object (ADD(-S)-0.1d
and 0.02d, %, for object and assembly, per row).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed rotation (QR of a Gaussian matrix, signs fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


class Randomised:
    """The lanpose stage with some of its language outputs replaced by random numbers (the
    network's output dict, per call): ``action`` (the action head's probabilities),
    ``assembly`` (the regressed assembly pose), ``reader`` (the action passed in the grounding)."""

    def __init__(self, stage: Any, what: set[str], seed: int = 0) -> None:
        import torch

        self.stage, self.what = stage, what
        self.rng = np.random.default_rng(seed)
        network = stage._network

        def randomised_network(obs, grounding, instruction):  # type: ignore[no-untyped-def]
            boxes, rois, K, p = network(obs, grounding, instruction)
            p = dict(p)
            if "action" in what and "action_prob" in p:
                p["action_prob"] = torch.from_numpy(self.rng.dirichlet(np.ones(p["action_prob"].shape[-1]),
                                                                       size=p["action_prob"].shape[0])).float()
            if "assembly" in what:
                R = torch.from_numpy(random_rotation(self.rng)).to(p["R_asm"].dtype)[None]
                t = p["t"][1:2] + torch.from_numpy(self.rng.uniform(-0.1, 0.1, size=(1, 3))).to(p["t_asm"].dtype)
                p["R_asm"], p["t_asm"] = R, t
            return boxes, rois, K, p

        stage._network = randomised_network

    def _grounding(self, g):  # type: ignore[no-untyped-def]
        from cell.core.data.actions import ACTIONS

        if "reader" in self.what and g.action is not None:
            return replace(g, action=ACTIONS[int(self.rng.integers(len(ACTIONS)))])
        return g

    def estimate(self, obs, g, text):  # type: ignore[no-untyped-def]
        return self.stage.estimate(obs, self._grounding(g), text)

    def estimate_network(self, obs, g, text):  # type: ignore[no-untyped-def]
        return self.stage.estimate_network(obs, self._grounding(g), text)


ROWS = {  # name: (read_action, network_only, randomised outputs)
    "reader": (True, False, set()),
    "reader, randomised": (True, False, {"reader"}),
    "action head": (False, False, set()),
    "action head, randomised": (False, False, {"action"}),
    "action head, regressed assembly randomised": (False, False, {"assembly"}),
    "network alone": (False, True, set()),
    "network alone, language branch randomised": (False, True, {"assembly", "action"}),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--data", required=True)
    ap.add_argument("--images", type=int, default=300)
    ap.add_argument("--rows", default=";".join(ROWS), help="subset of the rows, separated by semicolons")
    ap.add_argument("--out", default="")
    args = ap.parse_args()

    from cell.core.evaluation.pose import evaluate
    from cell.core.logs import configure_logging
    from cell.core.session import open_session
    from cell.core.stages import StageContext

    configure_logging(level="warning")
    res: dict[str, Any] = {"data": args.data, "images": args.images, "rows": {}}
    for name in [r for r in args.rows.split(";") if r]:
        if name not in ROWS:
            raise SystemExit(f"unknown row {name!r}; choose from: {', '.join(ROWS)}")
        read_action, network_only, what = ROWS[name]
        session = open_session(plugins="lanpose", needed=["pose"])
        entry = session.entries["pose"]
        stage = entry.create(session.stage_configs.get("pose"))
        stage.setup(StageContext(plugin=entry.plugin))
        t0 = time.perf_counter()
        m = evaluate(Path(args.data), Randomised(stage, what), max_images=args.images, progress=False,
                     read_action=read_action, network_only=network_only)
        stage.close()
        row = {kind: {k: round(m[kind]["mean"][k], 2) for k in ("add_0.1d", "add_0.02d")} for kind in ("object", "assembly")}
        row.update(failures=m["failures"], images=m["images"], seconds=round(time.perf_counter() - t0, 1))
        res["rows"][name] = row
        sys.stderr.write(f"{name}: assembly {row['assembly']['add_0.1d']:.2f}  object {row['object']['add_0.1d']:.2f}\n")
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1))
    sys.stdout.write(json.dumps(res) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Headline figures against the D435i noise scale.

    python benchmarks/bench_sensor.py --data data/val [--images 150] [--scales 0,0.5,1,2] [--out DIR]

The first N images of an *ideal* datagen folder are passed through the D435i sensor model
(:mod:`cell.core.sensor`: depth from disparity with its noise, holes and registration error;
colour noise, exposure, white balance, vignetting, blur, JPEG) with every noise figure scaled by
0 (ideal), 0.5, 1 (the D435i model) and 2, image by image with the same seed, and measured as a
user meets the stages:

- grounding (``mdetr``, through ``ground``; a refusal is a miss): P@1 target / base, AP50,
  refused;
- pose (``lanpose``, through ``estimate`` with the ground-truth boxes and the action the
  instruction reader reads, as ``cell eval pose --read-action``; its Table II criteria): object ADD(-S) < 0.1 d (target and
  base, over all estimates rather than per block type) and assembly ADD(-S) < 0.1 d.

Writes ``sensor_scale.json`` and ``sensor_scale.png`` (one curve per figure) into ``--out`` and
prints the JSON. The sensor model is applied here to the saved renders (JPEG colour, 0.1 mm
depth), not during rendering as ``cell datagen --sensor d435i`` does.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np


def noisy(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, scale: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(rgb, depth) through the D435i model with every noise figure times ``scale``."""
    from dataclasses import replace

    from cell.core.sensor import D435iColor, D435iModel, d435i_color, d435i_depth

    if scale == 0:
        return rgb, depth
    rng = np.random.default_rng([seed, int(scale * 1000)])
    d = d435i_depth(depth, rng, (K[0, 0], K[1, 1], K[0, 2], K[1, 2]), model=replace(D435iModel(), scale=scale), rgb=rgb)
    c = d435i_color(rgb, rng, replace(D435iColor(), scale=scale))
    return c, d.astype(np.float32)


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--data", required=True)
    ap.add_argument("--images", type=int, default=150)
    ap.add_argument("--scales", default="0,0.5,1,2")
    ap.add_argument("--out", default="runs/bench_sensor")
    args = ap.parse_args()

    from tqdm import tqdm

    import cv2

    from cell.core.data import Camera, CameraIntrinsics, GroundedPhrase, GroundingResult, Observation
    from cell.core.errors import CellError
    from cell.core.evaluation.grounding import example_observation, ground_outcome, role_hits
    from cell.core.session import open_session
    from cell.core.stages import StageContext
    from cell.core.datasets.examples import load_examples
    from cell.core.datasets.records import read_records
    from cell.core.reader.reader import default_reader
    from cell.core.metrics import pose_correct

    session = open_session(plugins="mdetr,lanpose", needed=["grounding", "pose"])
    stages = {}
    for s in ("grounding", "pose"):
        e = session.entries[s]
        stages[s] = e.create(session.stage_configs.get(s))
        stages[s].setup(StageContext(plugin=e.plugin))
    exs = load_examples(args.data, limit=args.images)
    recs = read_records(Path(args.data), args.images)
    scales = [float(v) for v in args.scales.split(",")]
    res: dict[str, Any] = {"data": args.data, "images": len(exs), "scales": scales, "figures": {}}
    for scale in scales:
        hits = {"target": 0, "base": 0}
        refused = 0
        obj, asm, n_pose = 0, 0, 0
        for ex in tqdm(exs, desc=f"scale {scale:g}", unit="img"):
            ideal = example_observation(ex)
            rgb, depth = noisy(ideal.rgb, ideal.depth, ideal.camera.intrinsics.K, scale, ex.image_id)
            obs = Observation(rgb=rgb, camera=ideal.camera, depth=depth)
            out = ground_outcome(stages["grounding"], obs, ex.caption)
            refused += int(out.refused)
            for r, hit in role_hits(out.result, ex.boxes).items():
                hits[r] += int(hit)
        for rec in tqdm(recs, desc=f"pose, scale {scale:g}", unit="img"):
            roles = {d["role"]: d for d in rec.instances}
            if "target" not in roles or "base" not in roles:
                continue
            rgb = cv2.cvtColor(cv2.imread(str(rec.rgb_path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            raw = cv2.imread(str(rec.depth_path), cv2.IMREAD_UNCHANGED)
            depth = raw.astype(np.float32) * np.float32(getattr(rec, "_depth_scale") / 1000.0)
            rgb, depth = noisy(rgb, depth, rec.K, scale, rec.index)
            obs = Observation(rgb=rgb, camera=Camera(CameraIntrinsics.from_K(rec.K, rec.width, rec.height),
                                                     rec.T_world_cam), depth=depth)
            g = GroundingResult(GroundedPhrase(roles["target"]["box_xyxy"], 1.0, roles["target"].get("phrase", "")),
                                GroundedPhrase(roles["base"]["box_xyxy"], 1.0, roles["base"].get("phrase", "")),
                                (rec.width, rec.height), rec.instruction, default_reader().read(rec.instruction).action)
            n_pose += 1
            try:
                p = stages["pose"].estimate(obs, g, rec.instruction)
            except CellError:
                continue
            tt, bt = roles["target"]["type"], roles["base"]["type"]
            for T, truth, typ in ((p.T_cam_target, roles["target"]["T"], tt), (p.T_cam_base, roles["base"]["T"], bt)):
                obj += int(pose_correct(T[:3, :3], T[:3, 3], truth[:3, :3], truth[:3, 3], typ)["add_0.1d"])
            Ta = rec.T_cam_assembly
            asm += int(pose_correct(p.T_cam_assembly[:3, :3], p.T_cam_assembly[:3, 3], Ta[:3, :3], Ta[:3, 3], tt)["add_0.1d"])
        n = max(len(exs), 1)
        res["figures"][f"{scale:g}"] = {
            "p_at_1_target": hits["target"] / n, "p_at_1_base": hits["base"] / n, "refused": refused / n,
            "object_add_0.1d": 100 * obj / max(2 * n_pose, 1), "assembly_add_0.1d": 100 * asm / max(n_pose, 1)}
    for s in stages.values():
        s.close()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sensor_scale.json").write_text(json.dumps(res, indent=1))
    _plot(res, out / "sensor_scale.png")
    sys.stdout.write(json.dumps(res) + "\n")
    return 0


def _plot(res: dict[str, Any], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scales = res["scales"]
    figs = res["figures"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for key, label in (("p_at_1_target", "P@1 target"), ("p_at_1_base", "P@1 base"), ("refused", "refused")):
        a.plot(scales, [figs[f"{s:g}"][key] for s in scales], marker="o", label=label)
    a.set_xlabel("D435i noise scale (0 = ideal, 1 = the model)")
    a.set_title(f"grounding through ground ({res['images']} images)")
    a.legend()
    for key, label in (("object_add_0.1d", "object ADD(-S) < 0.1d"), ("assembly_add_0.1d", "assembly ADD(-S) < 0.1d")):
        b.plot(scales, [figs[f"{s:g}"][key] for s in scales], marker="o", label=label)
    b.set_xlabel("D435i noise scale (0 = ideal, 1 = the model)")
    b.set_ylabel("%")
    b.set_title("pose through estimate (ground-truth boxes)")
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())

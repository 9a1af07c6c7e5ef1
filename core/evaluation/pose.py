"""Table II of a pose stage: ADD(-S) at 0.02d / 0.05d / 0.1d, 2°2cm and 5°5cm, with the metrics
of :mod:`cell.core.metrics` (ADD(-S) as the BOP toolkit defines it, computed exactly on the
block meshes; rotation errors exact for continuous symmetries).

The evaluation of a dataset (Table II) runs the network on ground-truth boxes (or a grounding
plugin's boxes): the object pose of the target and of the base block, and the assembly pose
(grouped by the type of the block being placed, whose model points it is measured with).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import structlog

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.metrics import pose_correct

log = structlog.get_logger(__name__)

METRICS = ("add_0.02d", "add_0.05d", "add_0.1d", "deg2cm2", "deg5cm5")
def summarise(rows: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """{"mean": metrics, "per_block": {type: metrics}} in percent; the mean is over block types
    present (as the paper's table)."""
    per: dict[str, dict[str, float]] = {}
    for ty in BLOCK_TYPES:
        r = [c for t, c in rows if t == ty]
        if r:
            per[ty] = {m: round(100.0 * float(np.mean([c[m] for c in r])), 2) for m in METRICS}
    mean = {m: round(float(np.mean([v[m] for v in per.values()])), 2) if per else 0.0 for m in METRICS}
    return {"mean": mean, "per_block": per}


def evaluate(data_dir: Path, estimator: Any, *, grounder: Any = None, plots: Path | None = None,
             max_images: int = 0, progress: bool = True, read_action: bool = False,
             network_only: bool = False, rows: Path | None = None) -> dict[str, Any]:
    """Table II on a datagen folder through the :class:`PoseEstimator` contract: ``estimator``
    (set up) gets each image with the ground-truth boxes (or ``grounder``'s) and the
    instruction. ``read_action``: the ground-truth-box grounding also carries the action the
    learned instruction reader reads from the instruction (as the mdetr grounder reports it).
    ``network_only``: the estimator's network alone (:meth:`PoseEstimator.estimate_network`:
    RGB, regressed poses, the paper's setting) instead of :meth:`PoseEstimator.estimate`.
    ``rows``: also write one JSON line per image to this file (index, instruction, the failure
    or, per pose, the block type, ADD(-S) error in m and in diameters, rotation error in °,
    translation error in m, the visible fraction, and whether it is right at 0.1d).
    Returns {"object": …, "assembly": …, "images": n, "failures": n}; a failed estimate or
    grounding counts as wrong for every metric."""
    import cv2
    from cell.core.data import Camera, CameraIntrinsics, GroundedPhrase, GroundingResult, Observation
    from cell.core.errors import CellError, UsageError
    from cell.core.datasets.records import read_records

    recs = read_records(Path(data_dir), max_images)
    reader = None
    if read_action and grounder is None:
        from cell.core.reader.reader import default_reader
        reader = default_reader()
    obj_rows: list[tuple[str, dict[str, Any]]] = []
    asm_rows: list[tuple[str, dict[str, Any]]] = []
    examples: list[dict[str, Any]] = []
    skipped = failures = 0
    it = recs
    if progress:
        from tqdm import tqdm
        it = tqdm(recs, desc="eval pose", unit="img", mininterval=5)
    wrong = {m: False for m in METRICS}
    lines: list[dict[str, Any]] = []
    for rec in it:
        roles = {d["role"]: d for d in rec.instances}
        if "target" not in roles or "base" not in roles:
            skipped += 1
            continue
        tt, bt = roles["target"]["type"], roles["base"]["type"]
        bgr = cv2.imread(str(rec.rgb_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise UsageError(f"cannot read image {rec.rgb_path}")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        raw = cv2.imread(str(rec.depth_path), cv2.IMREAD_UNCHANGED) if rec.depth_path.exists() else None
        depth = None if raw is None else raw.astype(np.float32) * np.float32(getattr(rec, "_depth_scale") / 1000.0)
        try:
            obs = Observation(rgb=rgb, camera=Camera(CameraIntrinsics.from_K(rec.K, rec.width, rec.height),
                                                     rec.T_world_cam), depth=depth)
            if grounder is not None:
                g = grounder.ground(obs, rec.instruction)
            else:
                g = GroundingResult(target=GroundedPhrase(roles["target"]["box_xyxy"], 1.0, roles["target"].get("phrase", "")),
                                    base=GroundedPhrase(roles["base"]["box_xyxy"], 1.0, roles["base"].get("phrase", "")),
                                    image_size=(rec.width, rec.height), instruction=rec.instruction,
                                    action=reader.read(rec.instruction).action if reader is not None else None)
            p = (estimator.estimate_network if network_only else estimator.estimate)(obs, g, rec.instruction)
        except UsageError:  # e.g. no network-only mode: nothing to evaluate
            raise
        except CellError as exc:
            log.debug("estimate failed", image=rec.index, error=str(exc))
            failures += 1
            obj_rows += [(tt, wrong), (bt, wrong)]
            asm_rows.append((tt, wrong))
            lines.append({"image": rec.index, "instruction": rec.instruction, "error": f"{type(exc).__name__}: {exc}"})
            continue
        Tt, Tb, Ta = roles["target"]["T"], roles["base"]["T"], rec.T_cam_assembly
        ct = pose_correct(p.T_cam_target[:3, :3], p.T_cam_target[:3, 3], Tt[:3, :3], Tt[:3, 3], tt)
        cb = pose_correct(p.T_cam_base[:3, :3], p.T_cam_base[:3, 3], Tb[:3, :3], Tb[:3, 3], bt)
        ca = pose_correct(p.T_cam_assembly[:3, :3], p.T_cam_assembly[:3, 3], Ta[:3, :3], Ta[:3, 3], tt)
        obj_rows += [(tt, ct), (bt, cb)]
        asm_rows.append((tt, ca))
        lines.append({"image": rec.index, "instruction": rec.instruction, "action": g.action,
                      "target": _row(tt, ct, roles["target"]), "base": _row(bt, cb, roles["base"]),
                      "assembly": _row(tt, ca, None)})
        if plots is not None and len(examples) < 6:
            examples.append({"rgb": rgb, "K": rec.K, "instruction": rec.instruction,
                             "est": [(tt, p.T_cam_target), (bt, p.T_cam_base), (tt, p.T_cam_assembly)],
                             "gt": [(tt, Tt), (bt, Tb), (tt, Ta)]})
    if rows is not None:
        Path(rows).parent.mkdir(parents=True, exist_ok=True)
        Path(rows).write_text("".join(json.dumps(x) + "\n" for x in lines), encoding="utf-8")
    result = {"object": summarise(obj_rows), "assembly": summarise(asm_rows), "images": len(recs) - skipped,
              "failures": failures, "boxes": "grounding" if grounder is not None else "ground_truth",
              "read_action": bool(read_action and grounder is None), "network_only": bool(network_only)}
    if plots is not None:
        from cell.core.evaluation.plots import accuracy_curves, overlays
        Path(plots).mkdir(parents=True, exist_ok=True)
        accuracy_curves(obj_rows, asm_rows, Path(plots))
        overlays(examples, Path(plots))
    return result


def _row(block_type: str, c: dict[str, Any], inst: dict[str, Any] | None) -> dict[str, Any]:
    from cell.core.blocks.catalog import get_block
    d = get_block(block_type).diameter
    row = {"type": block_type, "add_m": round(float(c["_add"]), 5), "add_d": round(float(c["_add"]) / d, 4),
           "rot_deg": round(float(c["_re"]), 3), "trans_m": round(float(c["_te"]), 5), "right_0.1d": bool(c["add_0.1d"])}
    if inst is not None and "visib_fract" in inst:
        row["visib_fract"] = round(float(inst["visib_fract"]), 3)
    return row


def make_grounder(name: str):  # type: ignore[no-untyped-def]
    """Instantiate and set up the grounding stage of plugin ``name`` (through the plugin
    registry). Privileged oracle plugins need a simulator and are refused here."""
    from cell.core.discovery import CellPlugins
    plugins = CellPlugins()
    plugins.load([name])
    names = [e.name for e in plugins.registry.by_plugin(name) if e.stage == "grounding"]
    if not names:
        from cell.core.errors import PluginError
        raise PluginError(f"plugin {name!r} provides no grounding stage", plugin=name, stage="grounding")
    g = plugins.registry.get("grounding", names[0]).create()
    g.setup()
    return g


def _ground_boxes(grounder, rgb: np.ndarray, rec) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    from cell.core.data import Camera, CameraIntrinsics, Observation
    cam = Camera(CameraIntrinsics.from_K(rec.K, rec.width, rec.height), np.eye(4))
    g = grounder.ground(Observation(rgb=rgb, camera=cam), rec.instruction)
    return [np.asarray(g.target.box_xyxy, float), np.asarray(g.base.box_xyxy, float)]

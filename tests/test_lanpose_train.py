"""LanPose end to end on a tiny generated dataset: two-stage training of a tiny model (loss goes
down, checkpoint + resume), the PoseEstimator contract on a real `cell scene` image with typed
errors for bad input, and `cell eval pose --json`."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cell.plugins.pose.lanpose.config import ModelConfig, TrainConfig

TINY = ModelConfig(width=16, pnp_dim=32, lang_dim=32)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory) -> Path:
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import generate_dataset
    root = tmp_path_factory.mktemp("lanpose_data")
    generate_dataset(root, images=8, split="train", seed=11, config=DatagenConfig(shard_size=4), progress=False)
    return root


@pytest.fixture(scope="module")
def tiny_weights(tiny_data, tmp_path_factory) -> tuple[Path, Path]:
    import torch
    from cell.plugins.pose.lanpose.train import train
    torch.manual_seed(0)
    out = tmp_path_factory.mktemp("lanpose_run") / "tiny.safetensors"
    tcfg = TrainConfig(stage1_steps=80, stage2_steps=20, stage3_steps=40, batch=8, lr=2e-3, warmup=5, val_every=20,
                       val_images=2, variants=2, threads=1)
    train(tiny_data, out, mcfg=TINY, tcfg=tcfg, cache_dir=out.parent / "cache", progress=False)
    return out, out.parent / "cache"


def test_training_loss_goes_down_and_artifacts(tiny_weights) -> None:
    out, _ = tiny_weights
    rows = list(csv.DictReader(out.with_suffix(".csv").open()))
    s1 = [float(r["train_loss"]) for r in rows if r["stage"] == "1"]
    s2 = [float(r["train_loss"]) for r in rows if r["stage"] == "2"]
    s3 = [r for r in rows if r["stage"] == "3"]
    assert len(s1) == 4 and len(s2) == 1 and len(s3) == 2
    assert s1[-1] < s1[0] and (s1[-1] + s1[-2]) / 2 < 0.9 * s1[0], s1
    assert float(s3[-1]["train_loss"]) < float(s3[0]["train_loss"]), s3  # the type head learns
    assert all(0 <= float(r["val_type_acc"]) <= 100 for r in s3) and all(r["val_type_acc"] == "" for r in rows[:5])
    assert all(0 <= float(r["val_action_acc"]) <= 100 for r in s3)
    assert out.exists() and out.with_suffix(".png").exists()
    ck = Path(str(out) + ".ckpt")
    assert (ck / "model.safetensors").exists() and (ck / "opt.safetensors").exists() and (ck / "state.json").exists()
    assert not list(ck.glob("*.pt")) and not list(ck.glob("*.pkl"))


def test_resume_continues_from_checkpoint(tiny_data, tiny_weights, tmp_path) -> None:
    import shutil
    from cell.plugins.pose.lanpose.train import train
    out, cache = tiny_weights
    dst = tmp_path / "tiny.safetensors"
    shutil.copytree(str(out) + ".ckpt", str(dst) + ".ckpt")
    shutil.copy(out.with_suffix(".csv"), dst.with_suffix(".csv"))
    state = json.loads((Path(str(dst) + ".ckpt") / "state.json").read_text())
    state.update({"stage": 3, "step": 40})  # pretend stage 3 was interrupted after its last checkpoint
    (Path(str(dst) + ".ckpt") / "state.json").write_text(json.dumps(state))
    tcfg = TrainConfig(stage1_steps=80, stage2_steps=20, stage3_steps=50, batch=8, warmup=5, val_every=10,
                       val_images=2, variants=2)
    s = train(tiny_data, dst, mcfg=TINY, tcfg=tcfg, cache_dir=cache, resume=True, progress=False)
    assert s["stage3_steps"] == 50 and "stage1_steps" not in s and "stage2_steps" not in s
    rows = [r for r in csv.DictReader(dst.with_suffix(".csv").open()) if r["stage"] == "3"]
    assert [int(r["step"]) for r in rows] == [20, 40, 50]
    state.update({"stage": 2, "step": 20})  # a state that does not match the saved optimiser
    (Path(str(dst) + ".ckpt") / "state.json").write_text(json.dumps(state))
    with pytest.raises(ValueError, match="optimiser of stage 3"):
        train(tiny_data, dst, mcfg=TINY, tcfg=tcfg, cache_dir=cache, resume=True, progress=False)


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> tuple[np.ndarray, dict]:
    import cv2
    d = tmp_path_factory.mktemp("scene")
    subprocess.run([sys.executable, "-m", "cell.core.cli.main", "scene", "--seed", "3", "--out", str(d)], check=True,
                   capture_output=True, timeout=120)
    rgb = cv2.cvtColor(cv2.imread(str(d / "rgb.png")), cv2.COLOR_BGR2RGB)
    return rgb, json.loads((d / "scene.json").read_text())


def _grounding(rgb: np.ndarray, rec: dict):  # type: ignore[no-untyped-def]
    from cell.core.datagen.annotate import silhouette
    from cell.core.data import GroundedPhrase, GroundingResult
    K = np.array(rec["K"])
    T_cw = np.linalg.inv(np.array(rec["T_world_cam"]))
    by_id = {b["id"]: b for b in rec["blocks"]}
    boxes = {}
    for role in ("target", "base"):
        b = by_id[rec[f"{role}_id"]]
        _, (x, y, w, h) = silhouette(b["type"], T_cw @ np.array(b["T_world_block"]), K, rgb.shape[1], rgb.shape[0])
        boxes[role] = np.clip([x, y, x + w, y + h], 0, [rgb.shape[1], rgb.shape[0]] * 2).astype(float)
    return GroundingResult(GroundedPhrase(boxes["target"], 1.0), GroundedPhrase(boxes["base"], 1.0),
                           image_size=(rgb.shape[1], rgb.shape[0]), instruction=rec["instruction"])


def test_estimator_contract_on_cell_scene(tiny_weights, scene) -> None:
    from cell.core.data import Camera, CameraIntrinsics, GroundedPhrase, GroundingResult, Observation, PoseResult
    from cell.core.errors import InstructionError, ValidationError
    from cell.plugins.pose.lanpose.config import LanPoseConfig
    from cell.plugins.pose.lanpose.estimator import LanPoseEstimator
    from cell.plugins.pose.lanpose.weights import WeightsError
    rgb, rec = scene
    W, H = rec["image_size"]
    obs = Observation(rgb=rgb, camera=Camera(CameraIntrinsics.from_K(np.array(rec["K"]), W, H), np.array(rec["T_world_cam"])))
    g = _grounding(rgb, rec)
    est = LanPoseEstimator(LanPoseConfig(weights=str(tiny_weights[0]), threads=1))
    with est:
        res = est.estimate(obs, g, rec["instruction"])
        assert isinstance(res, PoseResult)
        for T in (res.T_cam_target, res.T_cam_base, res.T_cam_assembly):
            assert T.shape == (4, 4) and np.all(np.isfinite(T)) and T[2, 3] > 0
        assert 0 <= res.target_score <= 1
        with pytest.raises(InstructionError, match="empty"):
            est.estimate(obs, g, "   ")
        tiny_box = GroundingResult(GroundedPhrase(np.array([10.0, 10, 11.5, 11.5]), 1.0), g.base, image_size=(W, H))
        with pytest.raises(ValidationError, match="target box .* degenerate"):
            est.estimate(obs, tiny_box, rec["instruction"])
        outside = GroundingResult(g.target, GroundedPhrase(np.array([W - 20.0, 10, W + 40, 60]), 1.0), image_size=(W + 100, H))
        with pytest.raises(ValidationError, match="base box .* outside"):
            est.estimate(obs, outside, rec["instruction"])
    bad = tiny_weights[0].parent / "bad.safetensors"
    bad.write_bytes(b"not a safetensors file at all")
    with pytest.raises(WeightsError, match="bad.safetensors"):
        LanPoseEstimator(LanPoseConfig(weights=str(bad))).setup()


def test_network_only_is_the_network_alone(tiny_weights, scene) -> None:
    """``estimate_network`` gives the regressed poses: depth is not read (with or without a depth
    image the poses are identical), and the system's estimate with depth differs from them."""
    from cell.core.data import Camera, CameraIntrinsics, Observation
    from cell.plugins.pose.lanpose.config import LanPoseConfig
    from cell.plugins.pose.lanpose.estimator import LanPoseEstimator
    rgb, rec = scene
    W, H = rec["image_size"]
    cam = Camera(CameraIntrinsics.from_K(np.array(rec["K"]), W, H), np.array(rec["T_world_cam"]))
    depth = np.full((H, W), 0.5, np.float32)  # a flat table half a metre away
    g = _grounding(rgb, rec)
    with LanPoseEstimator(LanPoseConfig(weights=str(tiny_weights[0]), threads=1)) as est:
        a = est.estimate_network(Observation(rgb=rgb, camera=cam), g, rec["instruction"])
        b = est.estimate_network(Observation(rgb=rgb, camera=cam, depth=depth), g, rec["instruction"])
        for T, U in ((a.T_cam_target, b.T_cam_target), (a.T_cam_base, b.T_cam_base), (a.T_cam_assembly, b.T_cam_assembly)):
            np.testing.assert_array_equal(T, U)
        assert a.target_type is None and a.base_type is None
        rgb_only = est.estimate(Observation(rgb=rgb, camera=cam), g, rec["instruction"])
        np.testing.assert_allclose(rgb_only.T_cam_target, a.T_cam_target)  # no depth: the same direct branch


def test_a_stage_without_a_network_refuses_network_only() -> None:
    from cell.core.errors import UsageError
    from cell.core.stages import Grounder, PoseEstimator

    class Fixed(PoseEstimator):
        def estimate(self, observation, grounding, instruction):  # type: ignore[no-untyped-def]
            raise AssertionError("not called")

    class Named(Grounder):
        def ground(self, observation, instruction):  # type: ignore[no-untyped-def]
            raise AssertionError("not called")

    with pytest.raises(UsageError, match="no network-only mode"):
        Fixed().estimate_network(None, None, "x")  # type: ignore[arg-type]
    with pytest.raises(UsageError, match="no network-only mode"):
        Named().ground_network(None, "x")  # type: ignore[arg-type]


def test_cli_eval_pose_network_only(tiny_data, tiny_weights, capsys) -> None:
    from cell.core.cli.main import main
    rc = main(["eval", "pose", "--plugins", "lanpose", "--data", str(tiny_data), "--json", "--no-progress",
               "--weights", str(tiny_weights[0]), "--network-only"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["network_only"] is True and res["images"] > 0


def test_cli_eval_pose_json(tiny_data, tiny_weights, capsys, tmp_path) -> None:
    from cell.core.cli.main import main
    rc = main(["eval", "pose", "--plugins", "lanpose", "--data", str(tiny_data), "--json", "--no-progress",
               "--weights", str(tiny_weights[0]), "--plots", str(tmp_path / "plots"), "--rows", str(tmp_path / "rows.jsonl")])
    assert rc == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rows = [json.loads(line) for line in (tmp_path / "rows.jsonl").read_text().splitlines()]
    assert len(rows) == res["images"]
    by_type: dict[str, list[bool]] = {}  # the per-image rows give the table's object column back
    for r in rows:
        for role in ("target", "base"):
            if "error" in r:
                continue
            e = r[role]
            assert e["add_m"] >= 0 and e["rot_deg"] >= 0 and e["trans_m"] >= 0 and 0 <= e["visib_fract"] <= 1
            by_type.setdefault(e["type"], []).append(e["right_0.1d"])
    assert not any("error" in r for r in rows) or res["failures"] > 0
    if not res["failures"]:
        for ty, right in by_type.items():
            assert res["object"]["per_block"][ty]["add_0.1d"] == pytest.approx(100 * sum(right) / len(right), abs=0.01)
    keys = {"add_0.02d", "add_0.05d", "add_0.1d", "deg2cm2", "deg5cm5"}
    for part in ("object", "assembly"):
        assert set(res[part]) >= {"mean", "per_block"}
        assert set(res[part]["mean"]) == keys
        for v in res[part]["per_block"].values():
            assert set(v) == keys and all(0 <= x <= 100 for x in v.values())
    assert (tmp_path / "plots" / "accuracy_object.png").exists() and (tmp_path / "plots" / "overlay_0.png").exists()


def test_stage3_from_weights_without_type_head(tiny_data, tiny_weights, tmp_path) -> None:
    """Weights written before the type head existed load without it, and `--stages 3 --init`
    adds a trained type head to them, leaving every other tensor as it was."""
    import dataclasses
    import torch
    from safetensors.torch import load_file, save_file
    from cell.plugins.pose.lanpose.train import train
    from cell.plugins.pose.lanpose.weights import load_model, read_metadata
    out, cache = tiny_weights
    sd = {k: v for k, v in load_file(str(out)).items() if not k.startswith(("type_head.", "action_head."))}
    md = read_metadata(out)
    cfg = json.loads(md["model_config"])
    del cfg["type_head"], cfg["action_head"]  # as files written before the type and action heads
    old = tmp_path / "old.safetensors"
    from cell.core.weights import DIGEST_KEY
    kept = {k: v for k, v in md.items() if k != DIGEST_KEY}  # old files carry no digest of their tensors
    save_file(sd, str(old), metadata={**kept, "model_config": json.dumps(cfg)})
    model, _ = load_model(old)
    assert model.type_head is None and model.cfg.type_head is False and model.action_head is None
    with pytest.raises(RuntimeError, match="no type head"):
        model.block_type(torch.zeros(1, 3, 8, 8))
    new = tmp_path / "new.safetensors"
    s = train(tiny_data, new, mcfg=dataclasses.replace(TINY), tcfg=TrainConfig(stage3_steps=15, batch=8, val_every=15,
              val_images=2, variants=2, warmup=2), cache_dir=cache, progress=False, stages=(3,), init=old)
    assert s["stage3_steps"] == 15 and "stage1_steps" not in s
    sd_new = load_file(str(new))
    assert any(k.startswith("type_head.") for k in sd_new) and any(k.startswith("action_head.") for k in sd_new)
    for k, v in sd.items():
        assert torch.equal(sd_new[k], v), k
    with pytest.raises(ValueError, match="type_head = False"):
        train(tiny_data, tmp_path / "x.safetensors", mcfg=dataclasses.replace(TINY, type_head=False, action_head=False),
              tcfg=TrainConfig(stage3_steps=1), cache_dir=cache, progress=False, stages=(3,))


def test_fresh_language_branch_on_a_shared_geometry_branch(tiny_data, tiny_weights, tmp_path) -> None:
    """`--init FILE --fresh-language --stages 2`: a variant with another fusion layout trains its
    language branch from scratch on FILE's geometry branch, which stays exactly as it was."""
    import dataclasses
    import torch
    from safetensors.torch import load_file
    from cell.plugins.pose.lanpose.train import train
    from cell.plugins.pose.lanpose.weights import WeightsError
    out, cache = tiny_weights
    tcfg = TrainConfig(stage2_steps=6, batch=8, val_every=6, val_images=2, variants=2, warmup=2)
    concat = dataclasses.replace(TINY, fusion="concat")
    with pytest.raises(WeightsError):  # the other layout does not load as it is
        train(tiny_data, tmp_path / "strict.safetensors", mcfg=concat, tcfg=tcfg, cache_dir=cache, progress=False,
              stages=(2,), init=out)
    new = tmp_path / "concat.safetensors"
    train(tiny_data, new, mcfg=concat, tcfg=tcfg, cache_dir=cache, progress=False, stages=(2,), init=out,
          fresh_language=True)
    old, sd = load_file(str(out)), load_file(str(new))
    geometry = [k for k in sd if k.startswith(("backbone.", "geo_head.", "patch_pnp."))]
    assert geometry and all(torch.equal(sd[k], old[k]) for k in geometry)
    assert any(k.startswith("language.") and (k not in old or old[k].shape != sd[k].shape or not torch.equal(sd[k], old[k]))
               for k in sd)

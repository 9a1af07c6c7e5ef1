"""The mdetr Grounder contract on a `cell scene` image: valid results or typed refusals,
grayscale / other-size handling, ambiguity and nothing-grounded rules; `cell eval grounding`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from cell.core.data import Camera, CameraIntrinsics, GroundingResult, Observation
from cell.core.errors import AmbiguousReference, InstructionError, NothingGrounded
from cell.plugins.grounding.mdetr.config import DEFAULT_WEIGHTS, MdetrConfig, MdetrModelConfig
from cell.plugins.grounding.mdetr.grounder import ImageRefused, MdetrGrounder
from cell.plugins.grounding.mdetr.roles import RoleCandidate, RoleDecision

TINY = dict(backbone_channels=(8, 16, 16, 32), hidden_dim=32, nheads=2, enc_layers=1, dec_layers=1,
            dim_feedforward=64, num_queries=6)


@pytest.fixture(scope="module")
def scene(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("scene")
    subprocess.run([sys.executable, "-m", "cell.core.cli.main", "scene", "--seed", "3", "--out", str(out)],
                   check=True, capture_output=True, timeout=120)
    rec = json.loads((out / "scene.json").read_text())
    rgb = cv2.cvtColor(cv2.imread(str(out / "rgb.png")), cv2.COLOR_BGR2RGB)
    rec["rgb"] = rgb
    return rec


@pytest.fixture(scope="module")
def random_weights(tmp_path_factory) -> Path:
    import torch

    from cell.plugins.grounding.mdetr.checkpoint import save_weights
    from cell.plugins.grounding.mdetr.model import MDETR

    torch.manual_seed(0)
    cfg = MdetrModelConfig(**TINY)
    return save_weights(tmp_path_factory.mktemp("w") / "random.safetensors", MDETR(cfg), cfg, "minilm")


def _obs(rgb: np.ndarray) -> Observation:
    h, w = rgb.shape[:2]
    K = np.array([[610.0 * w / 640, 0, w / 2], [0, 610.0 * h / 480, h / 2], [0, 0, 1]])
    return Observation(rgb=rgb, camera=Camera(CameraIntrinsics.from_K(K, w, h), np.eye(4)))


def _grounder(weights: Path, **kw) -> MdetrGrounder:
    g = MdetrGrounder(MdetrConfig(weights=str(weights), **kw))
    g.setup()
    return g


def test_contract_on_scene_image(scene, random_weights) -> None:
    g = _grounder(DEFAULT_WEIGHTS)
    res = g.ground(_obs(scene["rgb"]), scene["instruction"])
    assert isinstance(res, GroundingResult) and res.image_size == (640, 480)
    assert res.action == scene["action"]
    for p in (res.target, res.base):
        assert 0 <= p.box_xyxy[0] < p.box_xyxy[2] <= 640 and 0 <= p.box_xyxy[1] < p.box_xyxy[3] <= 480
        assert 0.0 <= p.score <= 1.0


def test_low_confidence_is_nothing_grounded(scene, random_weights) -> None:
    g = _grounder(random_weights, min_score=0.99)
    with pytest.raises(NothingGrounded):
        g.ground(_obs(scene["rgb"]), scene["instruction"])


def test_bad_images_and_instructions(scene, random_weights) -> None:
    g = _grounder(DEFAULT_WEIGHTS)
    gray = np.repeat(cv2.cvtColor(scene["rgb"], cv2.COLOR_RGB2GRAY)[..., None], 3, axis=2)
    with pytest.raises(ImageRefused, match="grayscale"):
        g.ground(_obs(gray), scene["instruction"])
    with pytest.raises(ImageRefused, match="aspect ratio"):
        g.ground(_obs(np.ascontiguousarray(scene["rgb"][:, :400])), scene["instruction"])
    small = cv2.resize(scene["rgb"], (320, 240), interpolation=cv2.INTER_AREA)
    res = g.ground(_obs(small), scene["instruction"])
    assert res.image_size == (320, 240) and res.target.box_xyxy[2] <= 320
    with pytest.raises(InstructionError):
        g.ground(_obs(scene["rgb"]), "   ")


def test_ambiguous_reference_reports_candidates(scene, random_weights, monkeypatch) -> None:
    g = _grounder(random_weights)
    a = RoleCandidate(0, np.array([0.1, 0.1, 0.2, 0.2]), 0.8)
    b = RoleCandidate(1, np.array([0.6, 0.6, 0.7, 0.7]), 0.7)
    c = RoleCandidate(2, np.array([0.4, 0.1, 0.5, 0.2]), 0.9)
    dec = {"target": RoleDecision(a, (b,), (0, 3)), "base": RoleDecision(c, (), (4, 6))}
    monkeypatch.setattr(g, "infer", lambda rgb, text, depth=None, K=None, places=None: (dec, None))
    with pytest.raises(AmbiguousReference) as ei:
        g.ground(_obs(scene["rgb"]), scene["instruction"])
    assert ei.value.role == "target" and len(ei.value.candidates) == 2


@pytest.mark.skipif(not DEFAULT_WEIGHTS.exists(), reason="no shipped weights")
def test_shipped_weights_ground_the_scene_task(scene) -> None:
    g = _grounder(DEFAULT_WEIGHTS)
    # the contract allows a typed refusal; anything else (a bare exception, a malformed result) fails
    try:
        res = g.ground(_obs(scene["rgb"]), scene["instruction"])
    except (NothingGrounded, AmbiguousReference) as exc:
        assert str(exc)
        return
    assert isinstance(res, GroundingResult)


def test_cli_eval_grounding_on_tiny_set(tmp_path, random_weights) -> None:
    from cell.plugins.grounding.mdetr.toydata import write_toy_dataset

    write_toy_dataset(tmp_path / "toy", n=6, seed=2, size=(128, 96))
    r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "eval", "grounding", "--plugins", "mdetr",
                        "--data", str(tmp_path / "toy"), "--json", "--set", f"mdetr.weights='{random_weights}'"],
                       capture_output=True, text=True, timeout=120)
    m = json.loads(r.stdout)
    # random weights may refuse every image: the figures are printed, and the exit status says so
    assert r.returncode == (1 if m["refused"] == m["n_images"] else 0), r.stderr
    assert r.returncode == 0 or "every one of the 6 images was refused" in r.stderr
    for k in ("AP", "AP50", "AP75", "p_at_1_target", "p_at_1_base"):
        assert 0.0 <= m[k] <= 1.0
    assert m["n_images"] == 6


def test_network_only_is_the_network_alone(scene, random_weights) -> None:
    """``ground_network``: the network's best box per role, never a refusal (random weights and an
    absent colour, which ``ground`` refuses), depth not read, no action; an empty instruction is
    still an input error."""
    g = _grounder(random_weights)
    text = "put the purple cube on the purple bar"
    with pytest.raises((NothingGrounded, AmbiguousReference)):
        g.ground(_obs(scene["rgb"]), text)
    res = g.ground_network(_obs(scene["rgb"]), text)
    assert isinstance(res, GroundingResult) and res.action is None
    obs = _obs(scene["rgb"])
    depth = Observation(rgb=obs.rgb, camera=obs.camera, depth=np.full(obs.rgb.shape[:2], 0.5, np.float32))
    again = g.ground_network(depth, text)
    np.testing.assert_array_equal(res.target.box_xyxy, again.target.box_xyxy)
    with pytest.raises(InstructionError):
        g.ground_network(obs, " ")


def test_cli_eval_grounding_network_only(tmp_path, random_weights) -> None:
    from cell.plugins.grounding.mdetr.toydata import write_toy_dataset

    write_toy_dataset(tmp_path / "toy", n=4, seed=2, size=(128, 96))
    r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "eval", "grounding", "--plugins", "mdetr",
                        "--data", str(tmp_path / "toy"), "--json", "--network-only",
                        "--set", f"mdetr.weights='{random_weights}'"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    assert m["network_only"] is True and m["refused"] == 0 and m["n_images"] == 4


@pytest.mark.skipif(not DEFAULT_WEIGHTS.exists(), reason="no shipped weights")
def test_depth_tightens_the_grounded_boxes() -> None:
    """With the observation's depth the shipped grounder's boxes fit the visible blocks closer
    (datagen renders: their visible boxes are the truth)."""
    from cell.core.data.grounding import box_iou
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator

    g = _grounder(DEFAULT_WEIGHTS, ambiguity_ratio=2.0, min_score=0.0)
    gen = ImageGenerator(DatagenConfig())
    rgb_only, rgbd = [], []
    try:
        for i in range(5):
            s = gen.generate(21, i)
            truth = {}
            for inst in s.instances:
                x, y, w, h = inst.bbox_visib
                truth[inst.block_id] = np.array([x, y, x + w, y + h], float)
            cam = Camera(CameraIntrinsics.from_K(s.K, 640, 480), s.T_world_cam)
            try:
                a = g.ground(Observation(rgb=s.rgb, camera=cam), s.task.instruction)
                b = g.ground(Observation(rgb=s.rgb, camera=cam, depth=s.depth), s.task.instruction)
            except (NothingGrounded, AmbiguousReference):
                continue
            for role, bid in (("target", s.task.target_id), ("base", s.task.base_id)):
                ia = box_iou(getattr(a, role).box_xyxy, truth[bid])
                if ia >= 0.5:  # the right block: only the fit of its box is compared
                    rgb_only.append(ia)
                    rgbd.append(box_iou(getattr(b, role).box_xyxy, truth[bid]))
    finally:
        gen.close()
    assert len(rgbd) >= 4
    assert np.mean(rgbd) > 0.93 and np.mean(rgbd) > np.mean(rgb_only) + 0.03

"""Depth refinement of LanPose's direct-branch poses: with the exact object coordinates (the
training targets computed from a rendered image) a perturbed pose is pulled back onto the
ground truth, symmetric equivalents included; with too little evidence the pose is unchanged."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from cell.core.geometry import rotation_distance
from cell.core.datasets.records import read_records
from cell.plugins.pose.lanpose.data import allo_rotation, geo_targets
from cell.plugins.pose.lanpose.geometry import symmetry_transforms
from cell.plugins.pose.lanpose.refine import refine_pose
from cell.plugins.pose.lanpose.translation import roi_from_box


@pytest.fixture(scope="module")
def instances(tmp_path_factory) -> list[dict]:
    """(mask, xyz, roi, K, depth, T, type) of the well-visible blocks of 3 rendered images."""
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import generate_dataset
    root = tmp_path_factory.mktemp("refine_data")
    generate_dataset(root, images=3, split="val", seed=5, config=DatagenConfig(shard_size=3), progress=False)
    out = []
    for rec in read_records(Path(root)):
        depth = cv2.imread(str(rec.depth_path), cv2.IMREAD_UNCHANGED).astype(np.float32) * np.float32(rec._depth_scale / 1000)
        for inst in rec.instances:
            if inst["visib_fract"] < 0.6:
                continue
            mask = cv2.imread(str(rec.mask_dir / f"{rec.im_id:06d}_{inst['gt_id']:06d}.png"), cv2.IMREAD_GRAYSCALE) > 127
            T = inst["T"]
            Ss = symmetry_transforms(inst["type"])
            k = int(np.argmax(np.einsum("ij,kji->k", allo_rotation(T[:3, :3], T[:3, 3]), Ss[:, :3, :3])))
            roi = roi_from_box(inst["box_xyxy"], 1.5)
            m, xyz, _ = geo_targets(depth, mask, rec.K, T, Ss[k], roi, 32, inst["type"], 16)
            out.append({"mask": m.astype(np.float32), "xyz": np.moveaxis(xyz.astype(np.float32), -1, 0), "roi": roi,
                        "K": rec.K, "depth": depth, "T": T, "type": inst["type"]})
    assert len(out) >= 4
    return out


def _sym_err_deg(R: np.ndarray, R_gt: np.ndarray, block_type: str) -> float:
    S = symmetry_transforms(block_type)[:, :3, :3]
    return min(np.degrees(rotation_distance(R, R_gt @ s)) for s in S)


def test_translation_mode_recovers_translation(instances) -> None:
    errs = []
    for d in instances:
        T = d["T"]
        t_bad = T[:3, 3] + np.array([0.01, -0.008, 0.03])  # a typical RGB depth error: 3 cm
        r = refine_pose(T[:3, :3], t_bad, d["mask"], d["xyz"], d["roi"], d["K"], d["depth"],
                        symmetries=symmetry_transforms(d["type"]))
        assert r.mode == "translation" and r.n >= 12
        assert _sym_err_deg(r.R, T[:3, :3], d["type"]) < 0.5  # the rotation is the network's (up to symmetry)
        errs.append(np.linalg.norm(r.t - T[:3, 3]))
    assert np.median(errs) < 1.5e-3, errs


def test_without_symmetries_translation_comes_from_the_fit(instances) -> None:
    d = instances[0]
    T = d["T"]
    r = refine_pose(T[:3, :3], T[:3, 3] + 0.03, d["mask"], d["xyz"], d["roi"], d["K"], d["depth"])
    assert np.linalg.norm(r.t - T[:3, 3]) < 3e-3
    np.testing.assert_allclose(r.R, T[:3, :3])


def test_no_evidence_leaves_the_pose_unchanged(instances) -> None:
    d = instances[0]
    T = d["T"]
    for depth, mask in ((np.zeros_like(d["depth"]), d["mask"]), (d["depth"], np.zeros_like(d["mask"]))):
        r = refine_pose(T[:3, :3], T[:3, 3] + 0.03, mask, d["xyz"], d["roi"], d["K"], depth)
        assert r.mode == "none" and r.n == 0
        np.testing.assert_allclose(r.t, T[:3, 3] + 0.03)


def test_config_rejects_a_bad_gate_and_pad() -> None:
    from cell.core.errors import ConfigError
    from cell.plugins.pose.lanpose.config import LanPoseConfig
    with pytest.raises(ConfigError, match="snap_gate"):
        LanPoseConfig(snap_gate=float("nan"))
    with pytest.raises(ConfigError, match="pad_scale"):
        LanPoseConfig(pad_scale=0.5)


def test_phrase_block_type() -> None:
    from cell.plugins.pose.lanpose.estimator import phrase_block_type
    assert phrase_block_type("the yellow peg") == "peg"
    assert phrase_block_type("the cube that is red") == "cube"
    assert phrase_block_type("") is None
    assert phrase_block_type("that thing over there") is None


def test_coordinates_that_do_not_fit_the_depth_leave_the_pose_unchanged(instances) -> None:
    d = instances[0]
    T = d["T"]
    noise = np.random.default_rng(0).random(d["xyz"].shape).astype(np.float32)  # coordinates anywhere in ±5 cm
    r = refine_pose(T[:3, :3], T[:3, 3] + 0.03, d["mask"], noise, d["roi"], d["K"], d["depth"],
                    symmetries=symmetry_transforms(d["type"]))
    assert r.mode == "none" and r.residual > 0.01
    np.testing.assert_allclose(r.t, T[:3, 3] + 0.03)


def test_block_types_phrase_first_then_the_type_head() -> None:
    from cell.core.blocks.vocabulary import BLOCK_TYPES
    from cell.core.data import Camera, CameraIntrinsics, GroundedPhrase, GroundingResult, Observation
    from cell.plugins.pose.lanpose.estimator import resolve_block_types
    obs = Observation(rgb=np.zeros((48, 64, 3), np.uint8),
                      camera=Camera(CameraIntrinsics.from_K(np.array([[60.0, 0, 32], [0, 60, 24], [0, 0, 1]]), 64, 48),
                                    np.eye(4)))
    box = np.array([10.0, 10, 30, 30])
    P = np.full((2, len(BLOCK_TYPES)), 0.01)
    P[0, BLOCK_TYPES.index("tongue")] = 0.9
    P[1, BLOCK_TYPES.index("cylinder")] = 0.9
    g = GroundingResult(GroundedPhrase(box, 1.0, "the red piece"), GroundedPhrase(box, 1.0, "the blue block"),
                        image_size=(64, 48))
    eye = [np.eye(4), np.eye(4)]
    assert resolve_block_types(obs, g, eye, P) == (["tongue", "cylinder"], ["network", "network"])
    g2 = GroundingResult(GroundedPhrase(box, 1.0, "the red piece"), GroundedPhrase(box, 1.0, "the blue slotted block"),
                         image_size=(64, 48))
    assert resolve_block_types(obs, g2, eye, P) == (["tongue", "slot_block"], ["network", "phrase"])
    # the parsed action constrains the pair: "into" the hole needs a peg, whatever the head prefers
    P3 = np.full((2, len(BLOCK_TYPES)), 0.01)
    P3[0, BLOCK_TYPES.index("cylinder")], P3[0, BLOCK_TYPES.index("peg")] = 0.7, 0.2
    g3 = GroundingResult(GroundedPhrase(box, 1.0, "the red piece"), GroundedPhrase(box, 1.0, "the blue block with the hole"),
                         image_size=(64, 48), action="insert")
    assert resolve_block_types(obs, g3, eye, P3)[0][1] == "hole_block"
    assert resolve_block_types(obs, g3, eye, P3, action="insert")[0] == ["peg", "hole_block"]
    assert resolve_block_types(obs, g3, eye, P3)[0][0] == "cylinder"
    # the type the grounder read from the whole instruction comes before the phrase's own noun:
    # "into the hole of the orange box" names a block with a hole
    g4 = GroundingResult(GroundedPhrase(box, 1.0, "the white pin"),
                         GroundedPhrase(box, 1.0, "the orange box", block_type="hole_block"), image_size=(64, 48),
                         action="insert")
    assert resolve_block_types(obs, g4, eye, P) == (["peg", "hole_block"], ["phrase", "grounding"])
    # no type head and no depth: what the phrases do not name stays unknown
    assert resolve_block_types(obs, g2, eye, None) == ([None, "slot_block"], ["unknown", "phrase"])


def test_the_action_outranks_a_depth_size_the_type_head_doubts() -> None:
    """A real sensor widens a tongue's 10 mm side: its depth pixels measure as a bar. With the
    base a slot block and the action "combine" (only a tongue fits a slot), the type head's
    tongue is taken over the measured size; where the head rules the tongue out too, the
    measured bar stays and the wish is left to be refused as impossible."""
    from cell.core.blocks.vocabulary import BLOCK_TYPES
    from cell.core.data import Camera, CameraIntrinsics, GroundedPhrase, GroundingResult, Observation
    from cell.plugins.pose.lanpose.estimator import ACTION_TYPE_MIN_PROB, resolve_block_types, sized_types
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    depth = np.full((480, 640), 0.5, np.float32)  # a table 0.5 m below a camera looking straight down
    z, w, h = 0.48, 0.06, 0.03  # a 60 × 30 mm top 20 mm above it: a bar's height and footprint
    x0, x1, y0, y1 = 320 - 300 * w / z, 320 + 300 * w / z, 240 - 300 * h / z, 240 + 300 * h / z
    depth[int(y0):int(y1), int(x0):int(x1)] = z
    obs = Observation(rgb=np.zeros((480, 640, 3), np.uint8),
                      camera=Camera(CameraIntrinsics.from_K(K, 640, 480), np.eye(4)), depth=depth)
    box = np.array([x0 - 4, y0 - 4, x1 + 4, y1 + 4])
    assert sized_types(obs, [box]) == [["bar"]]
    g = GroundingResult(GroundedPhrase(box, 1.0, "the purple piece"), GroundedPhrase(box, 1.0, "the block with the slot"),
                        image_size=(640, 480), action="combine")
    eye = [np.eye(4), np.eye(4)]
    P = np.full((2, len(BLOCK_TYPES)), 0.01)
    P[0, BLOCK_TYPES.index("tongue")], P[0, BLOCK_TYPES.index("bar")] = 0.7, 0.2
    assert resolve_block_types(obs, g, eye, P, action="combine")[0] == ["tongue", "slot_block"]
    assert resolve_block_types(obs, g, eye, P)[0] == ["bar", "slot_block"]  # no action: the size decides
    P[0, BLOCK_TYPES.index("tongue")] = ACTION_TYPE_MIN_PROB / 2
    assert resolve_block_types(obs, g, eye, P, action="combine")[0] == ["bar", "slot_block"]


def test_the_network_action_is_the_most_probable_one_the_pair_allows() -> None:
    from cell.core.data.actions import ACTIONS
    from cell.plugins.pose.lanpose.estimator import choose_action
    p = [0.0] * len(ACTIONS)
    p[ACTIONS.index("insert")], p[ACTIONS.index("stack")], p[ACTIONS.index("left")] = 0.6, 0.3, 0.1
    assert choose_action(p, "hole_block", "peg") == "insert"
    assert choose_action(p, "cube", "peg") == "stack"  # no hole in a cube
    assert choose_action(p, "peg", "cube") == "left"  # nothing stacks on a peg
    with pytest.raises(ValueError):
        choose_action([1.0, 0.0], "cube", "peg")


def test_shipped_action_head_reads_the_action_of_plain_instructions() -> None:
    import torch

    from cell.core.data.actions import ACTIONS
    from cell.core.text.encoder import TextEncoder, TextEncoderConfig
    from cell.plugins.pose.lanpose.config import DEFAULT_WEIGHTS
    from cell.plugins.pose.lanpose.weights import load_model
    if not DEFAULT_WEIGHTS.exists():
        pytest.skip("no shipped lanpose weights")
    model, _ = load_model(DEFAULT_WEIGHTS)
    if model.action_head is None:
        pytest.skip("the shipped weights have no action head")
    said = {"insert": "insert the yellow peg into the blue block with the hole",
            "combine": "slide the red tongue into the slot of the green slotted block",
            "stack": "put the red cube on top of the green cube",
            "front": "place the cylinder in front of the white bar",
            "right": "put the peg to the right of the blue cube",
            "left": "place the orange cube left of the yellow bar",
            "back": "put the green bar behind the red cylinder"}
    tf = TextEncoder(TextEncoderConfig(model="minilm")).load().encode(list(said.values()))
    with torch.no_grad():
        pred = model.action(tf.features, tf.mask).argmax(1).tolist()
    right = sum(ACTIONS[i] == a for i, a in zip(pred, said))
    assert right >= 6, dict(zip(said, (ACTIONS[i] for i in pred)))

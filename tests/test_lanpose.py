"""LanPose plugin: shapes, rotation / translation parametrisations, losses, symmetric point
matching, BOP metrics, weights files and typed errors (fast, no dataset)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.plugins.pose.lanpose.config import ModelConfig
from cell.plugins.pose.lanpose.data import allo_rotation
from cell.core.metrics import add_s, pose_correct, rotation_error_deg
from cell.core.evaluation.pose import summarise
from cell.plugins.pose.lanpose.geometry import padded_symmetry_rotations, surface_points, symmetry_transforms
from cell.plugins.pose.lanpose.losses import geometry_loss, point_matching_loss
from cell.plugins.pose.lanpose.model import LanPose, coord2d
from cell.plugins.pose.lanpose.rotation import (allo_to_ego, closest_symmetric, ego_to_allo, matrix_to_rot6d,
                                                rot6d_to_matrix)
from cell.plugins.pose.lanpose.translation import site_targets, site_targets_torch, site_to_translation
from cell.plugins.pose.lanpose.weights import WeightsError, load_model, save_optimizer, load_optimizer, save_weights

torch.set_num_threads(1)
K = np.array([[610.0, 0, 320], [0, 610.0, 240], [0, 0, 1]])


def _rots(n: int, seed: int = 0) -> torch.Tensor:
    return torch.tensor(Rotation.random(n, random_state=seed).as_matrix(), dtype=torch.float32)


@pytest.mark.parametrize("fusion,param", [("cross_attention", "absolute"), ("concat", "relative")])
def test_shapes(fusion: str, param: str) -> None:
    cfg = ModelConfig(fusion=fusion, assembly_param=param)
    m = LanPose(cfg)
    B = 3
    roi = torch.tensor([[320.0, 240, 90, 60, 55]]).repeat(B, 1)
    out = m.direct(torch.rand(B, 3, 64, 64), roi, torch.tensor([[640.0, 480]]).repeat(B, 1))
    assert out.mask.shape == (B, 1, 32, 32) and out.xyz.shape == (B, 3, 32, 32)
    assert out.regions.shape == (B, cfg.n_regions + 1, 32, 32)
    assert out.rot6d.shape == (B, 6) and out.site.shape == (B, 3)
    mask = torch.ones(B, 7, dtype=torch.bool)
    mask[0, 5:] = False
    r6, o3 = m.assembly(out.geo, torch.randn(B, 7, 384), mask)
    assert r6.shape == (B, 6) and o3.shape == (B, 3)
    assert torch.isfinite(r6).all() and torch.isfinite(o3).all()


def test_coord2d_is_image_absolute() -> None:
    c = coord2d(torch.tensor([[320.0, 240, 64, 50, 50]]), torch.tensor([[640.0, 480]]), 32)
    assert c.shape == (1, 2, 32, 32)
    assert c[0, 0, 0, 0] == pytest.approx((320 - 32 + 1) / 640)
    assert c[0, 1, -1, 0] == pytest.approx((240 + 32 - 1) / 480)


def test_rot6d_roundtrip_and_orthonormal() -> None:
    R = _rots(16)
    assert torch.allclose(rot6d_to_matrix(matrix_to_rot6d(R)), R, atol=1e-5)
    Q = rot6d_to_matrix(torch.randn(16, 6))
    assert torch.allclose(Q.transpose(1, 2) @ Q, torch.eye(3).expand(16, 3, 3), atol=1e-5)
    assert torch.allclose(torch.linalg.det(Q), torch.ones(16), atol=1e-5)


def test_allocentric_egocentric() -> None:
    R = _rots(8, 1)
    t = torch.tensor(np.random.default_rng(0).uniform([-0.2, -0.2, 0.3], [0.2, 0.2, 0.7], (8, 3)), dtype=torch.float32)
    Ra = ego_to_allo(R, t)
    assert torch.allclose(allo_to_ego(Ra, t), R, atol=1e-5)
    Rn = np.stack([allo_rotation(R[i].double().numpy(), t[i].double().numpy()) for i in range(8)])
    assert np.allclose(Rn, Ra.numpy(), atol=1e-5)
    # on the optical axis allocentric = egocentric
    t0 = torch.tensor([[0.0, 0.0, 0.5]])
    assert torch.allclose(ego_to_allo(R[:1], t0), R[:1], atol=1e-6)
    # the same allocentric rotation looks the same: the ray rotation turns the optical axis onto the ray
    r = torch.nn.functional.normalize(t, dim=-1)
    z = allo_to_ego(torch.eye(3).expand(8, 3, 3), t) @ torch.tensor([0.0, 0, 1])
    assert torch.allclose(z, r, atol=1e-5)


def test_site_roundtrip() -> None:
    roi = np.array([300.0, 200, 90, 60, 50])
    t = np.array([0.05, -0.03, 0.45])
    d = site_targets(t, K, roi, 64)
    back = site_to_translation(torch.tensor(d)[None], torch.tensor(K, dtype=torch.float32)[None],
                               torch.tensor(roi, dtype=torch.float32)[None], 64)
    assert np.allclose(back[0].numpy(), t, atol=1e-6)
    dt = site_targets_torch(torch.tensor(t, dtype=torch.float32)[None], torch.tensor(K, dtype=torch.float32)[None],
                            torch.tensor(roi, dtype=torch.float32)[None], 64)
    assert np.allclose(dt[0].numpy(), d, atol=1e-5)


def test_site_sees_the_same_scene_at_half_resolution_at_the_same_distance() -> None:
    """A resized image with consistent intrinsics: the object looks half as big (the ROI is half
    the side) and so is the focal length in pixels; the targets, which are what the network
    predicts from the ROI's content, are the same, and so is the recovered translation."""
    t = np.array([0.05, -0.03, 0.45])
    roi = np.array([300.0, 200, 90, 60, 50])
    K2 = K.copy()
    K2[:2] /= 2.0
    roi2 = roi / 2.0
    d, d2 = site_targets(t, K, roi, 64), site_targets(t, K2, roi2, 64)
    np.testing.assert_allclose(d, d2, atol=1e-6)
    back = site_to_translation(torch.tensor(d)[None], torch.tensor(K2, dtype=torch.float32)[None],
                               torch.tensor(roi2, dtype=torch.float32)[None], 64)
    np.testing.assert_allclose(back[0].numpy(), t, atol=1e-6)


def test_geometry_loss_zero_when_perfect() -> None:
    G = 8
    m = (torch.rand(2, G, G) > 0.5).float()
    xyz = torch.rand(2, 3, G, G)
    reg = torch.randint(1, 5, (2, G, G)) * m.long()
    logits = torch.full((2, 5, G, G), -30.0)
    logits.scatter_(1, reg[:, None], 30.0)
    L = geometry_loss(torch.where(m[:, None] > 0, 30.0, -30.0), xyz, logits, m, xyz, reg)
    assert all(float(v) < 1e-6 for v in L.values())
    L2 = geometry_loss(torch.zeros(2, 1, G, G), xyz + 0.1, torch.zeros(2, 5, G, G), m, xyz, reg)
    assert all(float(v) > 0.05 for v in L2.values())


def test_symmetric_point_matching() -> None:
    t = BLOCK_TYPES.index("cube")
    syms = torch.tensor(padded_symmetry_rotations()[[t]], dtype=torch.float32)
    pts = torch.tensor(surface_points("cube", 200), dtype=torch.float32)[None]
    R_gt = _rots(1, 3)
    Rz90 = torch.tensor(Rotation.from_euler("z", 90, degrees=True).as_matrix(), dtype=torch.float32)[None]
    # a symmetric equivalent of the truth costs nothing, a 20° error does
    assert float(point_matching_loss(R_gt @ Rz90, R_gt, pts, syms)) < 1e-5
    R_off = torch.tensor(Rotation.from_euler("x", 20, degrees=True).as_matrix(), dtype=torch.float32)[None] @ R_gt
    assert float(point_matching_loss(R_off, R_gt, pts, syms)) > 0.05
    assert torch.allclose(closest_symmetric(R_gt @ Rz90, R_gt, syms), R_gt @ Rz90, atol=1e-5)
    # the non-symmetric loss (identity only) does penalise the 90° equivalent
    eye = torch.eye(3)[None, None]
    assert float(point_matching_loss(R_gt @ Rz90, R_gt, pts, eye)) > 0.1
    # gradient flows to the estimate
    r6 = matrix_to_rot6d(R_off).requires_grad_(True)
    point_matching_loss(rot6d_to_matrix(r6), R_gt, pts, syms).backward()
    assert r6.grad is not None and float(r6.grad.abs().sum()) > 0


def test_metrics_bop_semantics() -> None:
    R = Rotation.random(random_state=4).as_matrix()
    t = np.array([0.02, 0.01, 0.45])
    S = symmetry_transforms("cylinder")[5][:3, :3]
    assert add_s(R @ S, t, R, t, "cylinder") < 1e-3
    assert rotation_error_deg(R @ S, R, "cylinder") < 1e-3
    assert add_s(R, t + [0.1, 0, 0], R, t, "cube") == float("inf")  # ‖Δt‖ ≥ diameter
    c = pose_correct(R, t + [0.0, 0.0, 0.004], R, t, "hole_block")  # 4 mm: < 0.05d, > 0.02d
    assert c["add_0.1d"] and c["add_0.05d"] and not c["add_0.02d"] and c["deg2cm2"] and c["deg5cm5"]
    s = summarise([("cube", c), ("cube", {**c, "add_0.1d": False}), ("peg", c)])
    assert s["per_block"]["cube"]["add_0.1d"] == 50.0 and s["mean"]["add_0.1d"] == 75.0
    assert set(s["mean"]) == {"add_0.02d", "add_0.05d", "add_0.1d", "deg2cm2", "deg5cm5"}


def test_weights_roundtrip_and_errors(tmp_path) -> None:
    cfg = ModelConfig(width=16, pnp_dim=32, lang_dim=32)
    m = LanPose(cfg)
    p = save_weights(m, tmp_path / "w.safetensors", cfg, {"seed": 3})
    m2, md = load_model(p)
    assert m2.cfg == cfg and json.loads(md["seed"]) == 3
    for k, v in m.state_dict().items():
        assert torch.equal(v, m2.state_dict()[k])
    with pytest.raises(WeightsError, match="does not exist"):
        load_model(tmp_path / "missing.safetensors")
    bad = tmp_path / "corrupt.safetensors"
    bad.write_bytes(p.read_bytes()[:200])
    with pytest.raises(WeightsError, match="corrupt|not a readable"):
        load_model(bad)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 64)
    with pytest.raises(WeightsError):
        load_model(junk)
    from safetensors.torch import save_file
    other = tmp_path / "other.safetensors"
    save_file({"a": torch.zeros(2)}, str(other))
    with pytest.raises(WeightsError, match="not a LanPose weights file"):
        load_model(other)
    # tensors of a different architecture under a config that claims another → mismatch named
    mism = tmp_path / "mism.safetensors"
    save_weights(LanPose(ModelConfig(width=16, pnp_dim=32, lang_dim=32, n_regions=8)), mism, cfg)
    with pytest.raises(WeightsError, match="do not match"):
        load_model(mism)


def test_optimizer_state_roundtrip(tmp_path) -> None:
    lin = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(lin.parameters(), lr=1e-3)
    lin(torch.randn(4, 3)).sum().backward()
    opt.step()
    save_optimizer(opt, tmp_path / "opt.safetensors", {"step": 1})
    opt2 = torch.optim.Adam(lin.parameters(), lr=5.0)
    extra = load_optimizer(opt2, tmp_path / "opt.safetensors")
    assert extra["step"] == 1 and opt2.param_groups[0]["lr"] == 1e-3
    s1, s2 = opt.state_dict()["state"], opt2.state_dict()["state"]
    for i in s1:
        assert torch.equal(s1[i]["exp_avg"], s2[i]["exp_avg"])
        assert float(s1[i]["step"]) == float(s2[i]["step"])


def test_plugin_import_is_cheap() -> None:
    import subprocess
    import sys
    code = ("import sys; import cell.plugins.pose.lanpose.plugin, cell.plugins.pose.lanpose.config; "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


def test_canonical_rotation_is_symmetry_invariant_and_recomposes_the_assembly() -> None:
    """The view-canonical frame of a symmetric base does not depend on which symmetric
    equivalent the estimate is in, so ΔP to it composes back to the same assembly pose."""
    from cell.plugins.pose.lanpose.geometry import symmetry_transforms
    from cell.plugins.pose.lanpose.inference import decode_assembly
    from cell.plugins.pose.lanpose.rotation import canonical_rotation, matrix_to_rot6d
    for block in ("cube", "bar", "slot_block"):
        S = torch.tensor(symmetry_transforms(block)[:, :3, :3], dtype=torch.float32)
        R = _rots(4, seed=3)
        t = torch.tensor([[0.05, -0.02, 0.4]]).repeat(4, 1)
        syms = S[None].expand(4, -1, -1, -1)
        C = canonical_rotation(R, t, syms)
        for j in range(len(S)):
            Cj = canonical_rotation(R @ S[j], t, syms)
            assert torch.allclose(Cj, C, atol=1e-5), (block, j)
        # assembly = base · (0.03 m along the canonical x) with the base's rotation
        R_asm, t_asm = R, t + (C @ torch.tensor([0.03, 0.0, 0.0]))
        r6 = matrix_to_rot6d(C.transpose(1, 2) @ R_asm)
        o3 = (C.transpose(1, 2) @ (t_asm - t)[:, :, None])[:, :, 0] / 0.1
        m = LanPose(ModelConfig(assembly_param="canonical"))
        Ra, ta = decode_assembly(m, r6, o3, torch.eye(3)[None].expand(4, 3, 3), torch.zeros(4, 5),
                                 R @ S[-1], t, syms)  # the base estimate in another symmetric frame
        assert torch.allclose(ta, t_asm, atol=1e-5)
        assert torch.allclose(Ra, C @ (C.transpose(1, 2) @ R_asm), atol=1e-4)

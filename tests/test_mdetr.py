"""Tests of the mdetr grounding plugin: box ops, matcher, losses, roles, a few training steps,
checkpoint I/O and the published-checkpoint mapping, Table I evaluation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cell.plugins.grounding.mdetr.box_ops import box_cxcywh_to_xyxy, box_xyxy_to_cxcywh, generalized_box_iou
from cell.plugins.grounding.mdetr.config import MdetrModelConfig, full_size_config
from cell.plugins.grounding.mdetr.losses import SetCriterion
from cell.plugins.grounding.mdetr.matcher import HungarianMatcher

TINY = dict(image_size=(64, 48), backbone_channels=(8, 16, 16, 32), hidden_dim=32, nheads=2, enc_layers=1,
            dec_layers=2, dim_feedforward=64, num_queries=6)


def test_box_roundtrip_and_giou() -> None:
    b = torch.tensor([[0.5, 0.5, 0.2, 0.4], [0.1, 0.2, 0.1, 0.1]])
    assert torch.allclose(box_xyxy_to_cxcywh(box_cxcywh_to_xyxy(b)), b, atol=1e-6)
    x = box_cxcywh_to_xyxy(b)
    g = generalized_box_iou(x, x)
    assert torch.allclose(torch.diag(g), torch.ones(2))
    assert g[0, 1] < 0  # disjoint boxes: GIoU below zero


def _targets(S: int = 10) -> list[dict[str, torch.Tensor]]:
    pm = torch.zeros(2, S + 1)
    pm[0, 1:3] = 0.5
    pm[1, 5] = 1.0
    return [{"boxes": torch.tensor([[0.3, 0.3, 0.1, 0.1], [0.7, 0.6, 0.2, 0.2]]), "positive_map": pm,
             "all_boxes": torch.tensor([[0.3, 0.3, 0.1, 0.1], [0.7, 0.6, 0.2, 0.2], [0.1, 0.9, 0.1, 0.1]]),
             "roles": torch.tensor([0, 1, 1, 0, 0, 2, 0, -100])}]


def test_matcher_assigns_matching_queries() -> None:
    S, Q = 10, 6
    logits = torch.zeros(1, Q, S + 1)
    boxes = torch.full((1, Q, 4), 0.5)
    boxes[0, 4] = torch.tensor([0.3, 0.3, 0.1, 0.1])
    boxes[0, 1] = torch.tensor([0.7, 0.6, 0.2, 0.2])
    logits[0, 4, 1:3] = 5
    logits[0, 1, 5] = 5
    (qi, ti), = HungarianMatcher()({"pred_logits": logits, "pred_boxes": boxes}, _targets(S))
    assert dict(zip(ti.tolist(), qi.tolist())) == {0: 4, 1: 1}


def _outputs(good: bool, S: int = 10, Q: int = 6, L: int = 8) -> dict:
    logits = torch.zeros(1, Q, S + 1, requires_grad=False)
    boxes = torch.full((1, Q, 4), 0.5)
    if good:
        boxes[0, 0] = torch.tensor([0.3, 0.3, 0.1, 0.1])
        boxes[0, 1] = torch.tensor([0.7, 0.6, 0.2, 0.2])
        logits[0, 0, 1:3] = 8
        logits[0, 1, 5] = 8
        logits[0, 2:, S] = 8
    pq = torch.nn.functional.normalize(torch.randn(1, Q, 16), dim=-1)
    pt = torch.nn.functional.normalize(torch.randn(1, L, 16), dim=-1)
    return {"pred_logits": logits.requires_grad_(), "pred_boxes": boxes.requires_grad_(), "proj_queries": pq,
            "proj_tokens": pt, "text_mask": torch.tensor([[True] * 7 + [False]]), "aux_outputs": []}


def test_losses_prefer_correct_predictions_and_backprop() -> None:
    crit = SetCriterion()
    good, bad = _outputs(True), _outputs(False)
    lg, logs_g = crit(good, _targets())
    lb, logs_b = crit(bad, _targets())
    assert torch.isfinite(lg) and torch.isfinite(lb)
    assert logs_g["loss_ce"] < logs_b["loss_ce"] and logs_g["loss_bbox"] < 1e-6 and logs_g["loss_giou"] < 1e-5
    lb.backward()
    assert bad["pred_logits"].grad is not None and bad["pred_boxes"].grad.abs().sum() > 0


def test_roles_pick_target_and_base_from_token_mass() -> None:
    from cell.plugins.grounding.mdetr.roles import assign_roles

    S, Q, L = 10, 4, 6
    logits = torch.full((Q, S + 1), -5.0)
    logits[:, S] = 5.0
    logits[2, 1] = 9.0  # query 2 → token 1 (target)
    logits[0, 3] = 9.0  # query 0 → token 3 (base)
    boxes = torch.tensor([[0.2, 0.2, 0.1, 0.1], [0.5, 0.5, 0.1, 0.1], [0.8, 0.8, 0.1, 0.1], [0.4, 0.8, 0.1, 0.1]])
    rp = torch.tensor([[1.0, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1], [1, 0, 0], [1, 0, 0]])
    offsets = np.array([[0, 0], [0, 3], [4, 6], [7, 10], [11, 12], [0, 0]])
    d = assign_roles(logits, boxes, rp, torch.ones(L, dtype=torch.bool), offsets)
    assert d["target"].best.query == 2 and d["base"].best.query == 0
    assert d["target"].best.score > 0.9 and d["target"].span == (0, 3) and d["base"].span == (7, 10)


def test_tiny_model_trains_on_tiny_dataset(tmp_path) -> None:
    from cell.core.text.encoder import TextEncoder
    from cell.plugins.grounding.mdetr.data import GroundingData
    from cell.core.datasets.examples import load_examples
    from cell.plugins.grounding.mdetr.model import MDETR
    from cell.plugins.grounding.mdetr.toydata import write_toy_dataset

    torch.manual_seed(0)
    write_toy_dataset(tmp_path / "toy", n=8, seed=0, size=(64, 48))
    cfg = MdetrModelConfig(**TINY)
    data = GroundingData(load_examples(tmp_path / "toy"), cfg.image_size, TextEncoder().load(), cfg.num_token_slots)
    model = MDETR(cfg)
    crit = SetCriterion()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    images, feats, mask, targets = data.batch(list(range(8)))
    x = model.normalize_images(images)
    losses = []
    for _ in range(25):
        loss, _ = crit(model(x, feats, mask), targets)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert np.mean(losses[-3:]) < 0.8 * np.mean(losses[:3])


def test_training_data_from_several_folders_keeps_every_image(tmp_path) -> None:
    """``--data A,B``: both folders' images are loaded, their ids (each counting from 0) kept
    apart, so GroundingData (which skips ids it has) holds all of them."""
    from cell.core.errors import UsageError
    from cell.core.datasets.examples import ID_STRIDE, load_examples, load_examples_from
    from cell.plugins.grounding.mdetr.toydata import write_toy_dataset

    write_toy_dataset(tmp_path / "a", n=5, seed=0, size=(64, 48))
    write_toy_dataset(tmp_path / "b", n=4, seed=1, size=(64, 48))
    a, b = load_examples(tmp_path / "a"), load_examples(tmp_path / "b")
    both = load_examples_from(f"{tmp_path / 'a'}, {tmp_path / 'b'}")
    assert len(both) == len(a) + len(b) == 9
    assert len({e.image_id for e in both}) == 9
    assert [e.caption for e in both] == [e.caption for e in a + b]
    assert all(e.image_id >= ID_STRIDE for e in both[len(a):])
    assert len(load_examples_from(f"{tmp_path / 'a'},{tmp_path / 'b'}", limit=7)) == 7
    assert [e.image_id for e in load_examples_from(tmp_path / "a")] == [e.image_id for e in a]
    with pytest.raises(UsageError):
        load_examples_from(" , ")


def test_not_in_view_calibration_reads_the_decoded_phrases(tmp_path) -> None:
    """``collect_scores`` scores one absent role per caption and the weaker present role, both in
    0..1, decoded over the mentions or by the tagger's argmax; ``best_threshold`` never refuses
    more true captions than allowed."""
    from cell.core.text.encoder import TextEncoder
    from cell.plugins.grounding.mdetr.calibrate import best_threshold, collect_scores
    from cell.plugins.grounding.mdetr.data import GroundingData
    from cell.core.datasets.examples import load_examples
    from cell.plugins.grounding.mdetr.model import MDETR
    from cell.plugins.grounding.mdetr.toydata import write_toy_dataset

    torch.manual_seed(0)
    write_toy_dataset(tmp_path / "toy", n=6, seed=0, size=(64, 48))
    cfg = MdetrModelConfig(**TINY)
    data = GroundingData(load_examples(tmp_path / "toy"), cfg.image_size, TextEncoder().load(), cfg.num_token_slots)
    model = MDETR(cfg)
    absent, present = collect_scores(model, data, list(range(len(data))))
    assert absent.shape == present.shape == (len(data),)
    assert np.all((absent >= 0) & (absent <= 1)) and np.all((present >= 0) & (present <= 1))
    t, a, p = best_threshold(np.array([0.01, 0.02, 0.5]), np.array([0.3, 0.6, 0.7, 0.9]), 0.25)
    assert p == 0.25 and a == 1.0 and 0.5 < t <= 0.6  # refusing 0.3 (1 of 4 true) buys the absent 0.5
    t0, a0, p0 = best_threshold(np.array([0.01, 0.02, 0.5]), np.array([0.3, 0.6, 0.7, 0.9]), 0.0)
    assert p0 == 0.0 and a0 == 2 / 3 and 0.02 < t0 <= 0.3


def test_own_weights_roundtrip(tmp_path) -> None:
    from cell.plugins.grounding.mdetr.checkpoint import load_weights, save_weights
    from cell.plugins.grounding.mdetr.model import MDETR

    cfg = MdetrModelConfig(**TINY)
    m = MDETR(cfg)
    p = save_weights(tmp_path / "w.safetensors", m, cfg, "minilm", {"step": 3})
    m2, cfg2, meta = load_weights(p)
    assert cfg2 == cfg and meta["text_model"] == "minilm" and meta["step"] == "3"
    for (k, a), (_, b) in zip(m.state_dict().items(), m2.state_dict().items()):
        assert torch.equal(a, b), k


def test_published_checkpoint_mapping_full_size(tmp_path) -> None:
    """A randomly initialised full-size model (ResNet-101, d 256, 6+6, 100 queries, 256 logits)
    saved in MDETR's published layout loads back parameter for parameter."""
    from cell.plugins.grounding.mdetr.checkpoint import load_published, to_published_layout
    from cell.plugins.grounding.mdetr.model import MDETR

    torch.manual_seed(0)
    cfg = full_size_config()
    src = MDETR(cfg)
    sd = src.state_dict()
    assert "backbone.layer3.22.conv2.weight" in sd  # ResNet-101 depth
    text = {"embeddings.word_embeddings.weight": torch.randn(10, 768)}
    pub = to_published_layout(sd, text)
    assert "backbone.0.body.layer4.2.bn3.running_var" in pub and "transformer.decoder.layers.5.cross_attn_image.in_proj_weight" in pub
    assert "transformer.resizer.fc.weight" in pub and pub["class_embed.weight"].shape == (256, 256)
    pub["transformer.CLS.weight"] = torch.randn(1, 256)  # a head this plugin has no use for
    path = tmp_path / "pretrained_resnet101_checkpoint.pth"
    torch.save({"model": pub, "args": None}, path)
    model, mapping = load_published(path)
    assert mapping.text_encoder_state.keys() == text.keys() and "transformer.CLS.weight" in mapping.ignored
    got = model.state_dict()
    assert got.keys() == sd.keys()
    for k in sd:
        assert torch.equal(got[k], sd[k]), k


def test_published_efficientnet_is_detected() -> None:
    from cell.plugins.grounding.mdetr.checkpoint import map_published_state_dict

    sd = {"backbone.0.body.conv_stem.weight": torch.zeros(1), "backbone.0.body.blocks.0.0.bn1.weight": torch.zeros(1),
          "transformer.encoder.layers.0.linear1.weight": torch.zeros(1), "transformer.text_encoder.pooler.dense.bias": torch.zeros(1)}
    m = map_published_state_dict(sd)
    assert m.backbone_kind == "efficientnet" and set(m.backbone_state) == {"conv_stem.weight", "blocks.0.0.bn1.weight"}
    assert set(m.model_state) == {"encoder.layers.0.linear1.weight"} and set(m.text_encoder_state) == {"pooler.dense.bias"}


def test_table_one_with_pycocotools() -> None:
    from cell.core.metrics import table_one

    gts = [{"target": np.array([10, 10, 50, 50.0]), "base": np.array([60, 60, 120, 100.0])} for _ in range(4)]
    sizes = [(160, 120)] * 4
    perfect = [{r: (g[r], 0.9) for r in g} for g in gts]
    m = table_one(gts, perfect, sizes)
    assert m["AP"] > 0.99 and m["AP50"] > 0.99 and m["p_at_1_target"] == 1.0 and m["p_at_1_base"] == 1.0
    shifted = [{r: (g[r] + np.array([8, 0, 8, 0.0]), 0.9) for r in g} for g in gts]
    m2 = table_one(gts, shifted, sizes)
    assert m2["AP50"] > 0.99 and m2["AP"] < 0.8
    none = table_one(gts, [None] * 4, sizes)
    assert none["AP"] == 0.0 and none["p_at_1_target"] == 0.0


def test_absent_variant_replaces_one_phrase_with_an_absent_colour() -> None:
    from cell.plugins.grounding.mdetr.data import make_target
    from cell.core.datasets.examples import GroundingExample, absent_variant

    cap = "Pick up the drum, then stack it on the white object!"
    ex = GroundingExample(1, None, 640, 480, cap, "stack", None,  # type: ignore[arg-type]
                          {"target": np.array([10, 10, 50, 50.0]), "base": np.array([60, 60, 120, 100.0])},
                          {"target": (8, 16), "base": (35, 51)}, np.array([[10, 10, 50, 50.0], [60, 60, 120, 100.0]]),
                          {"colors": ["red", "white", "orange"]})
    for image_id in range(6):
        ex.image_id = image_id
        role, text, spans = absent_variant(ex)
        phrase = text[spans[role][0]:spans[role][1]]
        assert not any(c in phrase for c in ("red", "crimson", "white", "ivory", "orange"))
        other = "base" if role == "target" else "target"
        assert text[spans[other][0]:spans[other][1]] == cap[ex.spans[other][0]:ex.spans[other][1]]
    offsets = np.array([[0, 0]] + [[i, i + 1] for i in range(len(text))])
    t = make_target(ex, offsets, len(offsets), 80, spans=spans, absent=role)
    assert t["boxes"].shape == (1, 4) and t["positive_map"].shape == (1, 81)
    assert (t["roles"] == {"target": 1, "base": 2}[role]).sum() == spans[role][1] - spans[role][0]


def test_role_confidence_is_the_margin_over_the_strongest_alternative() -> None:
    import numpy as np

    from cell.plugins.grounding.mdetr.roles import RoleCandidate, RoleDecision

    box = np.array([0.1, 0.1, 0.2, 0.2])
    best = RoleCandidate(0, box, 0.9)
    assert RoleDecision(best, (), None).confidence() == 0.9
    d = RoleDecision(best, (RoleCandidate(1, box + 0.5, 0.6), RoleCandidate(2, box + 0.3, 0.2)), None)
    assert abs(d.confidence() - 0.3) < 1e-9
    # a depth-verified choice can score below a rival: no negative confidence
    assert RoleDecision(RoleCandidate(0, box, 0.01), (RoleCandidate(1, box + 0.5, 0.4),), None).confidence() == 0.0
    # each named check the choice fails scales it by FAILED_CHECK_FACTOR; unnamed checks do not
    from cell.plugins.grounding.mdetr.roles import FAILED_CHECK_FACTOR as F
    shown = RoleDecision(best, (), None, color="green", color_fit=True, type_name="cube", type_fit=True)
    assert shown.failed_checks() == 0 and shown.confidence() == 0.9
    unshown = RoleDecision(best, (), None, color="green", color_fit=None, type_name="cube", type_fit=True)
    assert unshown.failed_checks() == 1 and abs(unshown.confidence() - 0.9 * F) < 1e-12
    worst = RoleDecision(best, (), None, color="green", color_fit=False, type_fit=False, relation_fit=False)
    assert worst.failed_checks() == 3 and abs(worst.confidence() - 0.9 * F ** 3) < 1e-12
    assert RoleDecision(best, (), None, type_fit=None, relation_fit=None).failed_checks() == 0
    # a box whose block depth could not measure as one block is less sure; without depth, no change
    from cell.plugins.grounding.mdetr.roles import UNMEASURED_FACTOR as U
    assert abs(RoleDecision(best, (), None, measured=False).confidence() - 0.9 * U) < 1e-12
    assert RoleDecision(best, (), None, measured=True).confidence() == 0.9
    assert RoleDecision(best, (), None, measured=None).confidence() == 0.9

"""The grounding files are COCO that other tools read: pycocotools scores the ground truth
against itself at AP 1.0 (boxes and masks), the phrase spans are in MDETR's layout, and the
masks decode to the visible pixels."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from cell.core.cli.main import main
from cell.core.datagen.coco import annotation_id, phrase_spans, rle

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")  # pycocotools on numpy 2


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("coco") / "ds"
    assert main(["datagen", "--out", str(out), "--images", "3", "--split", "val", "--seed", "5", "--shard-size", "3",
                 "--width", "320", "--no-progress"]) == 0
    return out


def _self_ap(gt_file: Path, iou_type: str) -> float:
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO(str(gt_file))
        dets = [{**a, "score": 1.0} for a in gt.dataset["annotations"]]
        for d in dets:
            d.pop("id")
        dt = gt.loadRes(dets)
        ev = COCOeval(gt, dt, iou_type)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return float(ev.stats[0])


def test_pycocotools_scores_the_ground_truth_at_one(dataset: Path) -> None:
    gt_file = dataset / "grounding_val.json"
    assert _self_ap(gt_file, "bbox") == pytest.approx(1.0)
    assert _self_ap(gt_file, "segm") == pytest.approx(1.0)


def test_ids_spans_and_masks(dataset: Path) -> None:
    from pycocotools import mask as mask_utils

    g = json.loads((dataset / "grounding_val.json").read_text())
    assert min(a["id"] for a in g["annotations"]) >= 1
    for im in g["images"]:
        tpe = im["tokens_positive_eval"]
        assert len(tpe) == 2 and all(isinstance(p[0], list) and len(p[0]) == 2 for p in tpe)
        for role, span in zip(("target", "base"), phrase_spans(im)):
            ann = next(a for a in g["annotations"] if a["image_id"] == im["id"] and a["role"] == role)
            assert span == tuple(ann["tokens_positive"][0])
    for a in g["annotations"]:
        seg = a["segmentation"]
        m = mask_utils.decode(mask_utils.frPyObjects(seg, *seg["size"]))
        assert int(m.sum()) == a["area"]
        ys, xs = np.nonzero(m)
        x, y, w, h = a["bbox"]
        assert (xs.min(), ys.min(), xs.max() + 1 - xs.min(), ys.max() + 1 - ys.min()) == (x, y, w, h)
    assert main(["datagen", "check", str(dataset)]) == 0


def test_rle_and_the_old_span_layout() -> None:
    from pycocotools import mask as mask_utils

    rng = np.random.default_rng(0)
    for m in (rng.random((7, 5)) > 0.5, np.ones((3, 4), bool), np.zeros((2, 2), bool)):
        enc = rle(m)
        back = mask_utils.decode(mask_utils.frPyObjects(enc, *enc["size"])).astype(bool)
        assert np.array_equal(back, m) and sum(enc["counts"]) == m.size
    assert rle(np.ones((1, 2), bool))["counts"] == [0, 2]
    assert phrase_spans({"tokens_positive_eval": [[[1, 4]], [[6, 9]]]}) == [(1, 4), (6, 9)]
    assert phrase_spans({"tokens_positive_eval": [[1, 4], [6, 9]]}) == [(1, 4), (6, 9)]  # older datasets
    assert phrase_spans({}) == [None, None]
    assert annotation_id(0, 0) == 1


def test_check_flags_id_zero_and_the_old_layout(dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(dataset, bad)
    f = bad / "grounding_val.json"
    g = json.loads(f.read_text())
    g["annotations"][0]["id"] = 0
    g["images"][0]["tokens_positive_eval"] = [s[0] for s in g["images"][0]["tokens_positive_eval"]]
    f.write_text(json.dumps(g))
    assert main(["datagen", "check", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "count from 1" in out and "tokens_positive_eval" in out

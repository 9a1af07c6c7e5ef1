"""cell datagen: format, determinism across worker counts, resumption, bad input, check, show.

Small datasets (8 images, shards of 4) are rendered for real with PyBullet.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cell.core.cli.main import main
from cell.core.datagen import bop
from cell.core.datagen.check import check_dataset
from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
from cell.core.datagen.errors import DatagenError
from cell.plugins.hardware.pybullet.datagen.generator import generate_dataset, image_seed

N, SHARD = 8, 4


def _gen(tmp: Path, name: str, workers: int) -> Path:
    out = tmp / name
    rc = main(["datagen", "--out", str(out), "--images", str(N), "--split", "train", "--seed", "7",
               "--workers", str(workers), "--shard-size", str(SHARD), "--no-progress"])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def ds(tmp_path_factory) -> Path:
    return _gen(tmp_path_factory.mktemp("dg"), "two_workers", 2)


@pytest.fixture(scope="module")
def ds1(tmp_path_factory) -> Path:
    return _gen(tmp_path_factory.mktemp("dg"), "one_worker", 1)


def test_layout_is_bop(ds: Path) -> None:
    assert (ds / "models" / "models_info.json").exists()
    assert sorted(p.name for p in (ds / "train").iterdir()) == ["000000", "000001"]
    sd = ds / "train" / "000000"
    cams, gts, infos = (bop.read_json(sd / f) for f in ("scene_camera.json", "scene_gt.json", "scene_gt_info.json"))
    assert sorted(cams, key=int) == [str(i) for i in range(SHARD)] and set(gts) == set(infos) == set(cams)
    assert cams["0"]["depth_scale"] == 0.1 and len(cams["0"]["cam_K"]) == 9
    for g, inf in zip(gts["0"], infos["0"]):
        assert set(g) == {"obj_id", "cam_R_m2c", "cam_t_m2c"}
        assert 300 < g["cam_t_m2c"][2] < 800  # mm
        assert {"bbox_obj", "bbox_visib", "px_count_visib", "visib_fract", "px_count_all"} <= set(inf)
    depth = bop.read_depth(sd / "depth" / "000000.png", 0.1)
    assert depth.dtype == np.float32 and 0.2 < float(np.median(depth[depth > 0])) < 0.8
    assert (sd / "rgb" / "000000.jpg").exists()
    assert (sd / "mask_visib" / "000000_000000.png").exists()


def test_grounding_file_mdetr_style(ds: Path) -> None:
    g = bop.read_json(ds / "grounding_train.json")
    assert [im["id"] for im in g["images"]] == list(range(N))
    assert len(g["categories"]) == 7
    for im in g["images"]:
        anns = [a for a in g["annotations"] if a["image_id"] == im["id"]]
        roles = [a["role"] for a in anns]
        assert roles.count("target") == 1 and roles.count("base") == 1
        for a in anns:
            for s, e in a["tokens_positive"]:
                assert im["caption"][s:e] == a["phrase"]
        T = np.asarray(im["T_cam_assembly"])
        assert T.shape == (4, 4) and abs(np.linalg.det(T[:3, :3]) - 1) < 1e-6
        assert im["action"] and im["template_id"]


def test_check_passes(ds: Path, capsys) -> None:
    assert main(["datagen", "check", str(ds)]) == 0
    assert "ok" in capsys.readouterr().out


def test_worker_count_does_not_change_results(ds: Path, ds1: Path) -> None:
    assert (ds / "grounding_train.json").read_bytes() == (ds1 / "grounding_train.json").read_bytes()
    for s in ("000000", "000001"):
        assert (ds / "train" / s / "scene_gt.json").read_bytes() == (ds1 / "train" / s / "scene_gt.json").read_bytes()
    a = bop.read_rgb(ds / "train" / "000001" / "rgb" / "000002.jpg")
    b = bop.read_rgb(ds1 / "train" / "000001" / "rgb" / "000002.jpg")
    assert np.array_equal(a, b)


def test_seeds_differ_per_image_and_dataset() -> None:
    seeds = {image_seed(s, i) for s in (1, 999) for i in range(2000)}
    assert len(seeds) == 4000


def test_check_reports_problems(ds: Path, tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(ds, bad)
    g = bop.read_json(bad / "grounding_train.json")
    g["annotations"][0]["tokens_positive"] = [[0, 10_000]]
    bop.write_json(bad / "grounding_train.json", g)
    (bad / "train" / "000001" / "mask_visib" / "000001_000000.png").unlink()
    info = bop.read_json(bad / "train" / "000000" / "scene_gt_info.json")
    info["0"][0]["bbox_visib"] = [630, 470, 50, 50]
    bop.write_json(bad / "train" / "000000" / "scene_gt_info.json", info)
    assert main(["datagen", "check", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "outside the caption" in out and "mask_visib missing" in out and "outside the 640×480 image" in out


def test_show_writes_figure(ds: Path, tmp_path: Path) -> None:
    import cv2
    out = tmp_path / "fig.png"
    assert main(["datagen", "show", str(ds), "--index", "3", "--out", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] == 640 and img.shape[0] > 480


def test_resume_skips_finished_shards_and_cleans_temp(ds: Path, tmp_path: Path) -> None:
    d = tmp_path / "resume"
    shutil.copytree(ds, d)
    shutil.rmtree(d / "train" / "000001")
    stale = d / "train" / ".tmp-000001-99999"
    (stale / "rgb").mkdir(parents=True)
    rep = generate_dataset(d, images=N, split="train", seed=7, workers=1,
                           config=DatagenConfig(shard_size=SHARD), progress=False)
    assert rep.rendered == SHARD and rep.skipped_shards == 1
    assert not stale.exists()
    assert (d / "grounding_train.json").read_bytes() == (ds / "grounding_train.json").read_bytes()
    assert sum(rep.counts["action"].values()) == N
    assert check_dataset(d) == []


def test_killed_run_resumes(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "cell.core.cli.main", "datagen", "--out", str(out), "--images", "6",
           "--shard-size", "2", "--seed", "3", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while time.time() - t0 < 60 and not (out / "train" / "000000").exists():
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = bop.split_scenes(out, "train")
    assert 1 <= len(done) <= 3
    for sd in done:  # finished shards are complete
        assert len(bop.read_json(sd / "scene_gt.json")) == 2
    assert subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode == 0
    assert check_dataset(out) == []
    assert not list((out / "train").glob(".tmp-*"))


def test_refuses_non_dataset_folder_unless_forced(tmp_path: Path, capsys) -> None:
    d = tmp_path / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("mine")
    args = ["datagen", "--out", str(d), "--images", "1", "--shard-size", "1", "--no-progress"]
    assert main(args) == 1
    assert "not a cell dataset" in capsys.readouterr().err
    assert main(args + ["--force"]) == 0
    assert (d / "notes.txt").exists() and check_dataset(d) == []


def test_mismatching_rerun_refused(ds: Path, tmp_path: Path) -> None:
    d = tmp_path / "again"
    shutil.copytree(ds, d)
    with pytest.raises(DatagenError, match="different seed"):
        generate_dataset(d, images=N, split="train", seed=8, config=DatagenConfig(shard_size=SHARD), progress=False)


def test_no_space_and_no_permission_are_clear(tmp_path: Path, monkeypatch) -> None:
    from cell.plugins.hardware.pybullet.datagen import generator

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(generator.bop, "write_png", full)
    with pytest.raises(DatagenError, match="no space left"):
        generate_dataset(tmp_path / "full", images=1, split="train", seed=0, config=DatagenConfig(shard_size=1),
                         progress=False)
    monkeypatch.undo()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(DatagenError):
        generate_dataset(blocker / "sub", images=1, split="train", seed=0, progress=False)
    if os.geteuid() != 0:  # root ignores permission bits
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(DatagenError, match="no permission"):
            generate_dataset(ro / "ds", images=1, split="train", seed=0, progress=False)


def test_summary_counts(ds: Path, capsys) -> None:
    g = bop.read_json(ds / "grounding_train.json")
    summ = [bop.read_json(s / "shard_summary.json") for s in bop.split_scenes(ds, "train")]
    actions = sum((sum(s["counts"]["action"].values()) for s in summ))
    assert actions == N == len(g["images"])
    assert sum(sum(s["counts"]["block_type"].values()) for s in summ) == sum(
        len(v) for s in bop.split_scenes(ds, "train") for v in bop.read_json(s / "scene_gt.json").values())


def test_d435i_sensor_data_has_realistic_depth_and_exact_annotations(ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "d435i"
    assert main(["datagen", "--out", str(out), "--images", "4", "--split", "train", "--seed", "7", "--workers", "1",
                 "--shard-size", str(SHARD), "--no-progress", "--sensor", "d435i"]) == 0
    assert json.loads((out / "dataset.json").read_text())["splits"]["train"]["config"]["sensor"] == "d435i"
    for name in ("scene_gt.json", "scene_camera.json"):   # the same scenes and poses as the ideal data
        assert (out / "train" / "000000" / name).read_text() == (ds / "train" / "000000" / name).read_text()
    scale = DatagenConfig().depth_scale_mm
    for k in range(4):
        real = bop.read_depth(out / "train" / "000000" / "depth" / f"{k:06d}.png", scale)
        ideal = bop.read_depth(ds / "train" / "000000" / "depth" / f"{k:06d}.png", scale)
        assert (real == 0).mean() > 0.003 and (ideal == 0).mean() < 0.001
        v = (real > 0) & (ideal > 0)
        assert 2e-4 < np.median(np.abs(real[v] - ideal[v])) < 5e-3


def test_px_count_all_counts_the_part_beyond_the_image_border() -> None:
    """BOP's ``px_count_all`` is the whole silhouette, what the image border cuts off included:
    a cube centred on the image's left edge, unoccluded, is about half visible."""
    from cell.core.datagen.annotate import instance_gt, silhouette

    W, H = 320, 240
    K = np.array([[300.0, 0, W / 2], [0, 300.0, H / 2], [0, 0, 1]])
    x_edge = (0.0 - K[0, 2]) / K[0, 0] * 0.5  # camera x (m) of the left border at 0.5 m
    T = np.eye(4)
    T[:3, 3] = [x_edge, 0.0, 0.5]
    whole, _ = silhouette("cube", T, K, W, H, margin=(W, H))
    inside = whole[H:2 * H, W:2 * W]
    seg = np.where(inside, 5, 0)  # the renderer's visible mask: the in-image half
    gt = instance_gt(1, "cube", "red", T, seg, np.ones((H, W), np.float32), 5, K)
    assert gt.px_count_visib == int(inside.sum())
    assert gt.px_count_all == int(whole.sum()) and gt.px_count_all > 1.8 * gt.px_count_visib
    assert 0.4 < gt.visib_fract < 0.55
    assert gt.bbox_obj[0] < 0 < gt.bbox_obj[0] + gt.bbox_obj[2]  # the unclipped box reaches past the border
    centred = T.copy()
    centred[0, 3] = 0.0
    whole_c, _ = silhouette("cube", centred, K, W, H, margin=(W, H))
    gt_c = instance_gt(1, "cube", "red", centred, np.where(whole_c[H:2 * H, W:2 * W], 5, 0),
                       np.ones((H, W), np.float32), 5, K)
    assert gt_c.visib_fract == 1.0

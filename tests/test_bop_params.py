"""The bop_toolkit ``dataset_params.py`` entry: measured from the files, printed as Python that
runs, checked by ``cell datagen check``, and BOP's split naming (``train_pbr``).

One small dataset (4 images, shards of 2) is rendered for real with PyBullet.
"""

from __future__ import annotations

import json
import math
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

from cell.core.cli.main import main
from cell.core.datagen import bop
from cell.core.datagen.bop_params import (
    PARAMS_FILE,
    dataset_params,
    python_entry,
    split_folder,
    split_name_and_type,
)
from cell.core.datagen.check import check_dataset


@pytest.fixture(scope="module")
def ds(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bp") / "cellblocks"
    for split, seed in (("train", 3), ("val", 4)):
        assert main(["datagen", "--out", str(out), "--images", "4", "--split", split, "--seed", str(seed),
                     "--shard-size", "2", "--width", "160", "--no-progress"]) == 0
    return out


def test_split_folders_follow_bop() -> None:
    assert split_folder("train", physically_based=True) == "train_pbr"
    assert split_folder("train", physically_based=False) == "train"
    assert split_folder("val", physically_based=True) == "val"
    assert split_name_and_type("train_pbr") == ("train", "pbr")
    assert split_name_and_type("val") == ("val", None)
    assert split_name_and_type("calib_d435i") == ("calib_d435i", None)


def test_written_entry_matches_the_files(ds: Path) -> None:
    stored = json.loads((ds / PARAMS_FILE).read_text())
    measured = json.loads(json.dumps(dataset_params(ds)))
    assert measured.pop("name") == "cellblocks" and stored == measured
    info = bop.read_json(ds / "models" / "models_info.json")
    assert stored["obj_ids"] == sorted(int(k) for k in info) == list(range(1, 8))
    assert stored["symmetric_obj_ids"] == stored["obj_ids"]  # every block has a symmetry
    assert sorted(stored["splits"]) == ["train", "val"]
    for folder, sp in stored["splits"].items():
        assert sp["split_type"] is None and sp["im_size"] == [160, 120] and sp["rgb_ext"] == ".jpg"
        assert sp["scene_ids"] == [0, 1]
        # every GT translation's norm lies in the depth range, and it is tight
        norms = [np.linalg.norm(g["cam_t_m2c"]) for sid in sp["scene_ids"]
                 for gl in bop.read_json(ds / folder / f"{sid:06d}" / "scene_gt.json").values() for g in gl]
        assert sp["depth_range"] == pytest.approx([min(norms), max(norms)], abs=1e-3)
        lo, hi = sp["elev_range"]
        assert 0 < lo <= hi <= math.pi / 2  # the eye-in-hand camera looks down from above the blocks
        assert 0 <= sp["azimuth_range"][0] <= sp["azimuth_range"][1] < 2 * math.pi


def test_every_image_is_found_by_bop_path_templates(ds: Path) -> None:
    """The paths BOP's documented layout builds from the entry (``<split>[_<type>]/<scene:06d>/
    rgb|depth|mask_visib/…``) name every image and mask of every annotation."""
    p = dataset_params(ds)
    n = 0
    for sp in p["splits"].values():
        split_path = ds / (sp["split"] + (f"_{sp['split_type']}" if sp["split_type"] else ""))
        for sid in sp["scene_ids"]:
            sd = split_path / f"{sid:06d}"
            for im, gl in bop.read_json(sd / "scene_gt.json").items():
                assert (sd / "rgb" / f"{int(im):06d}{sp['rgb_ext']}").is_file()
                assert (sd / "depth" / f"{int(im):06d}{sp['depth_ext']}").is_file()
                for k in range(len(gl)):
                    assert (sd / "mask_visib" / f"{int(im):06d}_{k:06d}.png").is_file()
                n += 1
    assert n == 8


def test_printed_entry_runs_as_a_dataset_params_branch(ds: Path) -> None:
    """The ``elif`` branch the command prints, run as bop_toolkit runs it (``p`` filled per split),
    gives the measured values."""
    params = dataset_params(ds, "cellblocks")
    text = python_entry(params)
    body = text[text.index("elif dataset_name"):]
    src = "def branch(dataset_name, split, split_type):\n    p = {}\n    rgb_ext = '.png'\n" + \
        textwrap.indent("if False:\n    pass\n" + body, "    ") + "    return p, rgb_ext, supported_error_types\n"
    ns: dict = {}
    exec(compile(src, "dataset_params_entry", "exec"), ns)  # noqa: S102 - the text under test
    for sp in params["splits"].values():
        p, ext, errs = ns["branch"]("cellblocks", sp["split"], sp["split_type"])
        assert p["scene_ids"] == sp["scene_ids"] and list(p["im_size"]) == sp["im_size"]
        assert list(p["depth_range"]) == sp["depth_range"] and ext == sp["rgb_ext"]
        assert "adi" in errs
    assert f"'cellblocks': {params['obj_ids']!r}," in text


def test_cli_prints_the_entry(ds: Path, capsys) -> None:
    assert main(["datagen", "params", str(ds), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "cellblocks"
    assert main(["datagen", "params", str(ds), "--name", "blocks"]) == 0
    assert "elif dataset_name == 'blocks':" in capsys.readouterr().out
    assert main(["datagen", "params", str(ds / "train")]) == 2


def test_check_reports_an_entry_that_disagrees(ds: Path, tmp_path: Path, capsys) -> None:
    assert check_dataset(ds) == []
    bad = tmp_path / "bad"
    shutil.copytree(ds, bad)
    p = json.loads((bad / PARAMS_FILE).read_text())
    p["splits"]["val"]["scene_ids"] = [0]
    p["symmetric_obj_ids"] = [1]
    (bad / PARAMS_FILE).write_text(json.dumps(p))
    probs = check_dataset(bad)
    assert any("split 'val' scene_ids [0]" in q for q in probs)
    assert any("symmetric_obj_ids [1]" in q for q in probs)


def test_check_wants_physically_based_training_images_in_train_pbr(ds: Path, tmp_path: Path) -> None:
    bad = tmp_path / "renamed"
    shutil.copytree(ds, bad)
    meta = json.loads((bad / "dataset.json").read_text())
    meta["splits"]["train"]["config"]["renderer"] = "blender"
    (bad / "dataset.json").write_text(json.dumps(meta))
    probs = check_dataset(bad)
    assert any("BOP tools look for it in train_pbr/" in q for q in probs)

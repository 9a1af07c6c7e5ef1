"""``cell datagen check`` on corrupt datasets as a user's disk produces them: every case exits 1
with a line naming the file and the field, never a traceback, and never "ok"."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("ds") / "data"
    subprocess.run([sys.executable, "-m", "cell.core.cli.main", "datagen", "--out", str(d), "--images", "3",
                    "--split", "val", "--seed", "5150", "--shard-size", "3", "--no-progress"],
                   check=True, capture_output=True, timeout=600)
    return d


def _check(d: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cell.core.cli.main", "datagen", "check", str(d)],
                          capture_output=True, text=True, timeout=300)


def _copy(dataset: Path, tmp_path: Path) -> Path:
    d = tmp_path / "data"
    shutil.copytree(dataset, d)
    return d


def _edit_json(path: Path, fn) -> None:  # type: ignore[no-untyped-def]
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def test_the_clean_dataset_is_ok(dataset: Path) -> None:
    r = _check(dataset)
    assert r.returncode == 0 and "ok" in r.stdout, r.stdout


def test_a_truncated_jpeg_is_found(dataset: Path, tmp_path: Path) -> None:
    d = _copy(dataset, tmp_path)
    jpg = sorted(d.glob("val/*/rgb/*.jpg"))[1]
    data = jpg.read_bytes()
    jpg.write_bytes(data[: len(data) * 2 // 3])
    r = _check(d)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert "image 1" in r.stdout and ("truncated" in r.stdout or "unreadable" in r.stdout), r.stdout


def _scene_file(d: Path, name: str) -> Path:
    return sorted(d.glob(f"val/*/{name}"))[0]


@pytest.mark.parametrize("case, edit, words", [
    ("splits as a list", lambda d: _edit_json(d / "dataset.json", lambda j: j.update(splits=list(j["splits"]))),
     "'splits' must map"),
    ("non-integer image id", lambda d: _edit_json(_scene_file(d, "scene_gt.json"),
                                                  lambda j: j.update({"one": j.pop("1")})), "is not an integer"),
    ("a short rotation", lambda d: _edit_json(_scene_file(d, "scene_gt.json"),
                                              lambda j: j["0"][0].update(cam_R_m2c=j["0"][0]["cam_R_m2c"][:5])),
     "image 0"),
    ("a missing key", lambda d: _edit_json(_scene_file(d, "scene_gt_info.json"),
                                           lambda j: j["2"][0].pop("px_count_visib")), "image 2"),
    ("not JSON", lambda d: _scene_file(d, "scene_camera.json").write_text("{ not json"), "malformed"),
])
def test_structural_corruption_is_reported_not_raised(dataset: Path, tmp_path: Path, case: str, edit, words: str) -> None:  # type: ignore[no-untyped-def]
    d = _copy(dataset, tmp_path)
    edit(d)
    r = _check(d)
    assert r.returncode == 1 and "Traceback" not in r.stderr + r.stdout, (case, r.stdout, r.stderr)
    assert words in r.stdout, (case, r.stdout)


def test_a_partial_dataset_reports_what_is_on_disk(dataset: Path, tmp_path: Path) -> None:
    d = _copy(dataset, tmp_path)
    _edit_json(d / "dataset.json", lambda j: j["splits"]["val"].update(complete=False, images=8, images_written=0))
    r = _check(d)
    assert r.returncode == 1 and "incomplete (3 of 8 images on disk)" in r.stdout, r.stdout

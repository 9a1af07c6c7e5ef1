"""Scene folders of one or several dataset folders (``--data a,b``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cell.core.datasets.records import find_split_dirs
from cell.core.errors import ValidationError


def _dataset(root: Path, scenes: int, split: str = "train") -> Path:
    for i in range(scenes):
        sd = root / split / f"{i:06d}"
        sd.mkdir(parents=True)
        (sd / "scene_gt.json").write_text("{}")
    (root / split / "000099").mkdir()  # an unfinished scene: no scene_gt.json
    return root


def test_one_and_several_folders(tmp_path: Path) -> None:
    a, b = _dataset(tmp_path / "a", 2), _dataset(tmp_path / "b", 3)
    assert [p.name for p in find_split_dirs(a)] == ["000000", "000001"]
    both = find_split_dirs(f"{a},{b}")
    assert [p.parent.parent.name for p in both] == ["a", "a", "b", "b", "b"]
    assert find_split_dirs(Path(f"{b}, {a}"))[0].parent.parent.name == "b"
    assert [p.name for p in find_split_dirs(a / "train")] == ["000000", "000001"]


def test_missing_or_empty_folder_is_refused(tmp_path: Path) -> None:
    a = _dataset(tmp_path / "a", 1)
    with pytest.raises(ValidationError, match="does not exist"):
        find_split_dirs(f"{a},{tmp_path / 'nope'}")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValidationError, match="no finished"):
        find_split_dirs(tmp_path / "empty")

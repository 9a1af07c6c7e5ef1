"""An ``--out`` that would overwrite a result, or that cannot be written, is refused before any
work (exit 2, one line naming the problem); ``--force`` replaces."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path


def _cell(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cell.core.cli.main", *argv], capture_output=True, text=True,
                          timeout=300)


def test_run_out_keeps_an_existing_result(tmp_path: Path) -> None:
    out = tmp_path / "ep"
    out.mkdir()
    (out / "result.json").write_text('{"kept": true}')
    t0 = time.perf_counter()
    r = _cell("run", "--plugins", "oracle-grounding,oracle-pose,pinocchio,pybullet", "--out", str(out))
    assert r.returncode == 2 and "already holds a result.json" in r.stderr and "--force" in r.stderr
    assert time.perf_counter() - t0 < 60  # refused before the episode
    assert json.loads((out / "result.json").read_text()) == {"kept": True}


def test_run_out_naming_a_file_is_refused_before_the_episode(tmp_path: Path) -> None:
    f = tmp_path / "a_file"
    f.write_text("x")
    r = _cell("run", "--plugins", "oracle-grounding,oracle-pose,pinocchio,pybullet", "--out", str(f))
    assert r.returncode == 2 and "is a file, not a folder" in r.stderr and "Traceback" not in r.stderr


def test_eval_grounding_out_file_is_not_overwritten(tmp_path: Path) -> None:
    f = tmp_path / "table.json"
    f.write_text("{}")
    r = _cell("eval", "grounding", "--plugins", "mdetr", "--data", str(tmp_path), "--out", str(f))
    assert r.returncode == 2 and "exists" in r.stderr and f.read_text() == "{}"
    r = _cell("eval", "grounding", "--plugins", "mdetr", "--data", str(tmp_path), "--out", str(tmp_path / "no" / "x.json"))
    assert r.returncode == 2 and "cannot be written" in r.stderr


def test_run_force_replaces_the_result(tmp_path: Path) -> None:
    out = tmp_path / "ep"
    out.mkdir()
    (out / "result.json").write_text('{"kept": true}')
    r = _cell("run", "--plugins", "oracle-grounding,oracle-pose,pinocchio,pybullet", "--seed", "3", "--out", str(out),
              "--force")
    assert r.returncode in (0, 1), r.stderr  # an episode ran (success or a failed episode)
    assert "success" in json.loads((out / "result.json").read_text())


def test_evals_refuse_a_folder_that_is_no_dataset_at_once(tmp_path: Path) -> None:
    for verb in ("pose", "grounding"):
        t0 = time.perf_counter()
        r = _cell("eval", verb, "--data", str(tmp_path / "missing"))
        assert r.returncode == 2 and "not a cell datagen folder" in r.stderr, (verb, r.stderr)
        assert time.perf_counter() - t0 < 10, verb  # before loading any model

"""The base distribution works without its extras (learning, motion, robot): the command line,
plugin discovery and checks run, and a stage whose extra is missing fails with the install
command, not a traceback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from cell.core.extras import EXTRA_OF_MODULE, missing_dependency_hint

BLOCKER = Path(__file__).parent / "fixtures" / "without_extras"


def _cell(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(BLOCKER))
    env.pop("CELL_PLUGINS", None)
    return subprocess.run([sys.executable, "-m", "cell.core.cli.main", *args], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=300)


def test_the_blocker_blocks(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(BLOCKER))
    r = subprocess.run([sys.executable, "-c", "import torch"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert r.returncode == 1 and "No module named 'torch'" in r.stderr


def test_base_commands_run_without_extras(tmp_path: Path) -> None:
    assert _cell("--help", cwd=tmp_path).returncode == 0
    listed = _cell("plugins", "list", "--json", cwd=tmp_path)
    assert listed.returncode == 0, listed.stderr
    assert {"mdetr", "lanpose", "pybullet", "pinocchio", "iiwa"} <= {d["name"] for d in json.loads(listed.stdout)}
    check = _cell("plugins", "check", "pybullet", cwd=tmp_path)
    assert check.returncode == 0, check.stdout + check.stderr
    assert _cell("train", "--help", cwd=tmp_path).returncode == 0


def test_a_stage_without_its_extra_names_the_install_command(tmp_path: Path) -> None:
    r = _cell("run", "--plugins", "oracle-grounding,oracle-pose,pinocchio,pybullet", "--seed", "1", "--json",
              cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    res = json.loads(r.stdout)
    assert res["failure_stage"] == "grasp" and res["error_type"] == "PluginImportError"
    assert 'pip install "cell-assembly[motion]"' in res["error"]


def test_missing_dependency_hint() -> None:
    assert missing_dependency_hint(ModuleNotFoundError("x", name="torch.nn")) == \
        ' (install it with: pip install "cell-assembly[learning]")'
    assert missing_dependency_hint(ModuleNotFoundError("x", name="someone_elses")) == ""
    assert missing_dependency_hint(ValueError("torch")) == ""
    assert set(EXTRA_OF_MODULE.values()) <= {"learning", "motion", "robot", "ray", "realsense"}

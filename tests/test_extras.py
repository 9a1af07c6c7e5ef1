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


def test_a_recorder_without_its_extra_names_the_install_command(tmp_path: Path) -> None:
    r = _cell("plugins", "check", "rerun", cwd=tmp_path)
    assert r.returncode != 0
    assert 'pip install "cell-assembly[rerun]"' in r.stdout + r.stderr, r.stdout + r.stderr


def test_missing_dependency_hint() -> None:
    assert missing_dependency_hint(ModuleNotFoundError("x", name="torch.nn")) == \
        ' (install it with: pip install "cell-assembly[learning]")'
    assert missing_dependency_hint(ModuleNotFoundError("x", name="someone_elses")) == ""
    assert missing_dependency_hint(ValueError("torch")) == ""
    assert set(EXTRA_OF_MODULE.values()) <= {"learning", "motion", "robot", "ray", "realsense", "rerun", "lerobot",
                                              "photoreal"}


def test_the_hint_table_follows_pyproject() -> None:
    """Every distribution an extra of pyproject.toml installs has its top-level modules in
    :data:`EXTRA_OF_MODULE`, pointing at that extra (read from the installed distributions)."""
    import importlib.metadata as md
    import re

    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    extras = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    modules_of: dict[str, set[str]] = {}
    for module, dists in md.packages_distributions().items():
        for d in dists:
            modules_of.setdefault(re.sub(r"[-_.]+", "-", d).lower(), set()).add(module)
    checked = 0
    for extra in ("learning", "motion", "robot"):
        for req in extras[extra]:
            dist = re.sub(r"[-_.]+", "-", re.split(r"[<>=!~;\[ ]", req, maxsplit=1)[0]).lower()
            mods = {m for m in modules_of.get(dist, set()) if not m.startswith("_")}
            assert mods, f"{dist} (extra {extra}) is not installed here"
            assert any(EXTRA_OF_MODULE.get(m) == extra for m in mods), (dist, extra, mods)
            checked += 1
    assert checked >= 10

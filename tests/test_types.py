"""The core and the first-party plugins type-check clean with mypy (settings: ``[tool.mypy]``
in pyproject.toml): one mypy run over ``cell.core`` and ``cell.plugins``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _mypy(target: Path, tmp: Path) -> subprocess.CompletedProcess[str]:
    # the repository root is the package `cell`: mypy sees it under that name through a link
    (tmp / "cell").symlink_to(target, target_is_directory=True)
    return subprocess.run([sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
                           "--cache-dir", str(tmp / ".mypy_cache"), "-p", "cell.core", "-p", "cell.plugins"],
                          capture_output=True, text=True, cwd=tmp, timeout=600)


def test_core_and_plugins_type_check(tmp_path: Path) -> None:
    r = _mypy(ROOT, tmp_path)
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-2000:]


def test_the_type_check_finds_an_error(tmp_path: Path) -> None:
    """The check can fail: a core module and a plugin module with a type error are both reported."""
    fake = tmp_path / "repo"
    fake.mkdir()
    (fake / "__init__.py").write_text("")
    for package in ("core", "plugins"):
        (fake / package).mkdir()
        (fake / package / "__init__.py").write_text("")
        (fake / package / "bad.py").write_text("def f(x: int) -> str:\n    return x\n")
    work = tmp_path / "work"
    work.mkdir()
    r = _mypy(fake, work)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "core/bad.py:2: error" in r.stdout and "plugins/bad.py:2: error" in r.stdout, r.stdout

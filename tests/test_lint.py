"""The code passes the project's lint (ruff, configured in pyproject.toml: pyflakes' undefined
names, unused imports and variables, and syntax errors)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUFF = [sys.executable, "-m", "ruff"]
"""ruff comes with the ``[test]`` extra; without it these tests fail (ModuleNotFoundError)."""


def test_ruff_finds_nothing() -> None:
    r = subprocess.run([*RUFF, "check", "--no-cache", "--output-format", "concise", str(ROOT)], capture_output=True,
                       text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]


def test_ruff_catches_an_unused_import(tmp_path) -> None:
    """The lint test has teeth: the same configuration flags a module with an unused import."""
    bad = tmp_path / "bad.py"
    bad.write_text("import os\n")
    r = subprocess.run([*RUFF, "check", "--no-cache", "--config", str(ROOT / "pyproject.toml"), str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "F401" in r.stdout, r.stdout + r.stderr

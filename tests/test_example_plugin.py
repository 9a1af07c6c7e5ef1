"""The example third-party plugin (examples/cell-colorseg), installed from its own folder as a
separate distribution, passes its own tests and the grounding conformance suite."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "cell-colorseg"
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    target = tmp_path_factory.mktemp("colorseg_site")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation", "-q",
                        "--target", str(target), str(EXAMPLE)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return target


def _env(site):
    return dict(os.environ, PYTHONPATH=str(site))


def test_installed_as_its_own_distribution(site, tmp_path):
    r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "plugins", "list", "--json"],
                       capture_output=True, text=True, env=_env(site), cwd=tmp_path, timeout=120)
    d = {p["name"]: p for p in json.loads(r.stdout)}
    assert d["colorseg"]["distribution"] == "cell-colorseg" and d["colorseg"]["stages"] == ["grounding"]


def test_its_own_tests_pass(site, tmp_path):
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(tmp_path),
                        "-c", os.devnull, str(EXAMPLE / "tests")], capture_output=True, text=True, env=_env(site),
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:]


def test_cli_conformance_check(site, tmp_path):
    r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "plugins", "check", "colorseg", "--conformance"],
                       capture_output=True, text=True, env=_env(site), cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "check_accuracy" in r.stdout and "0 failed" in r.stdout

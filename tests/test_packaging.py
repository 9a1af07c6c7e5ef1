"""Packaging: the distribution installs (regular and editable) into a fresh virtual
environment and imports from outside the checkout under the single name ``cell``; a
third-party plugin installed from its own folder is discovered through its entry point."""

import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HELLO = Path(__file__).parent / "fixtures" / "cell_hello"
pytestmark = pytest.mark.slow


def _venv(path: Path) -> Path:
    """A fresh venv that sees the packages of the environment running the tests (numpy, torch,
    setuptools …: a venv of the user's, or the base interpreter's), after its own: their folders
    are appended to its path by a ``.pth`` file, so their own ``.pth`` files (an editable cell of
    the outer environment) are not run and only the cell installed into the venv is found."""
    venv.EnvBuilder(system_site_packages=False, with_pip=False).create(path)
    py = path / "bin" / "python"
    own = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                         capture_output=True, text=True, check=True).stdout.strip()
    outer = [p for p in sys.path if p and Path(p).is_dir() and Path(p).name in ("site-packages", "dist-packages")]
    (Path(own) / "_outer_environment.pth").write_text("\n".join(outer) + "\n")
    return py


def _build_flags() -> list[str]:
    """``--no-build-isolation`` where the environment running the tests has the build backend
    pyproject.toml asks for (setuptools ≥ 68, and ``wheel`` for a setuptools before 70.1);
    otherwise pip builds in isolation, fetching the backend from the package index."""
    try:
        import setuptools
    except ImportError:
        return []
    major, minor = (int(v) for v in setuptools.__version__.split(".")[:2])
    if major < 68:
        return []
    if (major, minor) < (70, 1):
        try:
            import wheel  # noqa: F401
        except ImportError:
            return []
    return ["--no-build-isolation"]


def _pip(py: Path, *args: str, cwd: Path) -> None:
    # only cell itself is installed into the venv
    cmd = [sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", *_build_flags(), "-q", *args]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def _check_install(py: Path, tmp: Path, editable: bool) -> None:
    code = ("import cell, cell.core.orchestrator, cell.plugins, importlib.util as u, json;"
            "print(json.dumps({'file': cell.__file__, 'core': u.find_spec('core') is not None,"
            " 'plugins': u.find_spec('plugins') is not None}))")
    r = subprocess.run([str(py), "-c", code], capture_output=True, text=True, cwd=tmp, timeout=120)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert not info["core"] and not info["plugins"], "generic top-level names leaked"
    if editable:
        assert Path(info["file"]).resolve() == ROOT / "__init__.py"
    else:
        assert str(tmp) in info["file"], info["file"]  # the venv's copy, not the checkout
    r = subprocess.run([str(py), "-m", "cell.core.cli.main", "plugins", "list", "--json"],
                       capture_output=True, text=True, cwd=tmp, timeout=120)
    assert r.returncode == 0, r.stderr
    assert isinstance(json.loads(r.stdout), list)
    cli = tmp / "venv" / "bin" / "cell"
    assert cli.exists()


def test_regular_install_in_fresh_venv(tmp_path):
    py = _venv(tmp_path / "venv")
    _pip(py, str(ROOT), cwd=tmp_path)
    _check_install(py, tmp_path, editable=False)


def test_editable_install_in_fresh_venv(tmp_path):
    py = _venv(tmp_path / "venv")
    _pip(py, "-e", str(ROOT), cwd=tmp_path)
    _check_install(py, tmp_path, editable=True)


def test_third_party_plugin_from_its_own_folder(tmp_path):
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", *_build_flags(), "-q",
                        "--target", str(target), str(HELLO)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    env = dict(os.environ, PYTHONPATH=str(target))
    env.pop("CELL_PLUGINS", None)

    def cell(*a):
        return subprocess.run([sys.executable, "-m", "cell.core.cli.main", *a], capture_output=True, text=True,
                              env=env, cwd=tmp_path, timeout=120)

    listed = {d["name"]: d for d in json.loads(cell("plugins", "list", "--json").stdout)}
    assert listed["hello"] == {"name": "hello", "stages": ["grounding"], "distribution": "cell-hello",
                               "version": "0.3.0", "entry_point": "cell_hello.plugin"}
    chk = cell("plugins", "check", "hello")
    assert chk.returncode == 0, chk.stdout
    out = cell("--plugins", "hello", "hello", "--name", "iiwa")
    assert out.returncode == 0 and out.stdout.strip() == "hello, iiwa"
    assert cell("hello").returncode == 2  # its verb exists only when the plugin is loaded


def test_the_package_list_is_the_tree():
    """pyproject.toml lists every package under core/ and plugins/ (and nothing else), so a new
    folder cannot be left out of the distribution."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    listed = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    tree = ["cell"] + sorted("cell." + ".".join(p.parent.relative_to(ROOT).parts)
                             for top in ("core", "plugins") for p in (ROOT / top).rglob("__init__.py"))
    assert sorted(listed) == sorted(tree)
    assert not (ROOT / "setup.py").exists()  # one place for the package list

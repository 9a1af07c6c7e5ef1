"""Shared fixtures. ``toy_plugins`` makes the test-only plugins in tests/toyplugins
discoverable through real entry points: it writes a ``.dist-info`` with an
``entry_points.txt`` into a temporary folder and puts that folder on ``sys.path`` and on
``PYTHONPATH`` (for CLI subprocesses)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

if "PYTEST_XDIST_WORKER" in os.environ:
    # several test workers share the cores: each (and the processes it starts) gets its share of BLAS/OpenMP threads
    _share = max(1, (os.cpu_count() or 1) // max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))))
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_var, str(_share))

TOY_ROOT = Path(__file__).parent / "toyplugins"


@pytest.fixture(autouse=True)
def _structlog_config_per_test():  # type: ignore[no-untyped-def]
    """A test that configures logging (the CLI in-process, say) leaves the next one the
    configuration it found: a warning-level filter left behind would hide the debug events
    another test captures."""
    import structlog

    saved = structlog.get_config()
    yield
    structlog.configure(**saved)

TOY_PLUGINS = {
    "toy-driver": "toy_cell.plugins:driver",
    "toy-grounding": "toy_cell.plugins:grounding",
    "toy-pose": "toy_cell.plugins:pose",
    "toy-motion": "toy_cell.plugins:motion",
    "recorder": "toy_cell.plugins:recorder",
    "bad-factory": "toy_cell.broken:factory_raises",
    "nan-pose": "toy_cell.broken:nan_pose",
    "skew-pose": "toy_cell.broken:skew_pose",
    "wrong-type": "toy_cell.broken:wrong_type",
    "outside-box": "toy_cell.broken:outside_box",
    "bare-raise": "toy_cell.broken:bare_raise",
    "tiny-box": "toy_cell.broken:tiny_box",
    "whole-image-box": "toy_cell.broken:whole_image_box",
    "far-pose": "toy_cell.broken:far_pose",
    "strict": "toy_cell.broken:strict",
    "bad-hook": "toy_cell.broken:bad_hook",
    "broken-import": "toy_cell.broken_import",
}
TOY_STAGES = {
    "toy-driver.driver": "toy_cell.stages:ToyDriver",
    "toy-grounding.grounding": "toy_cell.stages:ToyGrounder",
    "toy-pose.pose": "toy_cell.stages:ToyPose",
    "toy-motion.grasp": "toy_cell.stages:ToyGrasp",
    "toy-motion.motion": "toy_cell.stages:ToyMotion",
}
TOY_SET = "toy-driver,toy-grounding,toy-pose,toy-motion"
TOY_STAGE_ARGS = ["--stage", "driver=toy-driver", "--stage", "grounding=toy-grounding", "--stage", "pose=toy-pose",
                  "--stage", "grasp=toy-motion", "--stage", "motion=toy-motion"]


def write_dist_info(folder: Path, dist: str, version: str, groups: dict[str, dict[str, str]]) -> None:
    """Write a minimal installed-distribution record with the given entry-point groups."""
    info = folder / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    lines = []
    for group, eps in groups.items():
        lines.append(f"[{group}]")
        lines += [f"{k} = {v}" for k, v in eps.items()]
        lines.append("")
    (info / "entry_points.txt").write_text("\n".join(lines))


@pytest.fixture(scope="session")
def toy_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    site = tmp_path_factory.mktemp("toy_site")
    write_dist_info(site, "cell-toy-plugins", "0.0.1", {"cell.plugins": TOY_PLUGINS, "cell.stages": TOY_STAGES})
    return site


@pytest.fixture()
def toy_plugins(toy_site: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Make the toy plugins discoverable in this process and in subprocesses."""
    for p in (str(TOY_ROOT), str(toy_site)):
        monkeypatch.syspath_prepend(p)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(toy_site), str(TOY_ROOT), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.delenv("CELL_PLUGINS", raising=False)
    monkeypatch.chdir(toy_site)  # no stray cell.toml
    yield toy_site
    for mod in [m for m in sys.modules if m.startswith("toy_cell")]:
        del sys.modules[mod]

"""The core knows no plugin: nothing under ``core/`` imports ``cell.plugins``, and the plugins'
commands reach the command line through entry points and ``cell_add_commands``."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from cell.core.cli.main import main

CORE = Path(__file__).resolve().parents[1] / "core"


def _imported_modules(tree: ast.AST) -> list[tuple[int, str]]:
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
                "import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant):
            out.append((node.lineno, str(node.args[0].value)))
    return out


def test_no_core_module_imports_a_plugin() -> None:
    files = sorted(CORE.rglob("*.py"))
    assert len(files) > 100  # the scan sees the whole core
    bad = [f"{f.relative_to(CORE.parent)}:{line} imports {mod}"
           for f in files for line, mod in _imported_modules(ast.parse(f.read_text(), str(f)))
           if mod == "cell.plugins" or mod.startswith("cell.plugins.")]
    assert not bad, "\n".join(bad)


def test_the_scan_finds_a_plugin_import() -> None:
    """The check above can fail: each kind of import it looks for is found."""
    src = ("import cell.plugins.pose\nfrom cell.plugins.grounding.mdetr import data\n"
           "def f():\n    from cell.plugins.hardware.pybullet.world import PyBulletWorld\n"
           "importlib.import_module('cell.plugins.motion')\n")
    mods = sorted(m for _, m in _imported_modules(ast.parse(src)))
    assert mods == ["cell.plugins.grounding.mdetr", "cell.plugins.hardware.pybullet.world", "cell.plugins.motion",
                    "cell.plugins.pose"]


def test_building_the_core_parser_loads_no_plugin() -> None:
    code = ("import sys\nfrom cell.core.cli.main import build_parser\nbuild_parser()\n"
            "import cell.core.evaluation.grounding, cell.core.evaluation.pose, cell.core.testing.scenes\n"
            "print(sorted(m for m in sys.modules if m.startswith('cell.plugins.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_plugin_commands_are_listed_and_run_without_plugins_flag(capsys: pytest.CaptureFixture[str],
                                                                    tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    top = capsys.readouterr().out
    for verb in ("datagen", "scene", "emulate", "iiwa", "train", "eval"):
        assert f"    {verb} " in top, verb
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    sub = capsys.readouterr().out
    for verb in ("reader", "grounding", "colours", "pose"):
        assert f"    {verb}" in sub, verb
    # a plugin's verb loads its plugin: datagen check of a folder that is not a dataset fails as a check
    assert main(["datagen", "check", str(tmp_path)]) == 1
    assert "problem" in capsys.readouterr().out


def test_gui_without_a_simulator_window_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["run", "--plugins", "oracle-grounding,oracle-pose,pinocchio,iiwa", "--gui"])
    assert rc == 2
    assert "--gui" in capsys.readouterr().err


def test_conformance_declarations_are_read_from_the_stage_class() -> None:
    from cell.core.testing.runner import overrides_for, stage_factory_for
    from cell.plugins.hardware.iiwa.driver import IiwaDriver

    assert overrides_for("lanpose", "pose") == {"max_add_s": 0.1, "min_pass_rate": 0.8}
    assert overrides_for("iiwa", "driver") == {}  # its suite bounds are the suite's own
    drv = stage_factory_for("iiwa", "driver")()
    assert isinstance(drv, IiwaDriver) and drv.config.port == 0 and drv.config.emulate == "pybullet"
    assert overrides_for("pybullet", "driver") == {}


def test_declared_bounds_only_tighten_the_suites() -> None:
    from cell.core.testing import DriverConformance, GroundingConformance
    from cell.core.testing.runner import tightened

    assert tightened({"max_init_seconds": 5.0}, GroundingConformance) == {"max_init_seconds": 0.5}
    assert tightened({"max_init_seconds": 0.1}, GroundingConformance) == {"max_init_seconds": 0.1}
    assert tightened({"tracking_tolerance": 0.01}, DriverConformance)["tracking_tolerance"] == 2e-3
    seeds = tightened({"scene_seeds": (7, 101)}, GroundingConformance)["scene_seeds"]
    assert seeds[:3] == tuple(GroundingConformance.scene_seeds) and 7 in seeds  # added to, never replaced

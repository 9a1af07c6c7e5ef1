"""Running the conformance suites of an installed plugin (``cell plugins check --conformance``).

A stage implementation tunes its suite with its class attribute
:attr:`~cell.core.stages.Stage.conformance`: {suite attribute: value}, e.g. ``{"min_iou": 0.7,
"expected_failures": {...}}``; the key ``config`` holds config values for the instance under
test (e.g. a driver pointed at its loopback emulator).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path
from typing import Any, Callable

from cell.core.discovery import CellPlugins
from cell.core.stages import Stage

_TEMPLATE = '''
import pytest
from cell.core.testing import SUITES
from cell.core.testing.runner import overrides_for, stage_factory_for

{classes}
'''

_CLASS = '''
class TestConformance_{ident}(SUITES["{stage}"]):
    locals().update(overrides_for("{plugin}", "{stage}"))

    @pytest.fixture
    def stage_factory(self):
        return stage_factory_for("{plugin}", "{stage}")
'''


def _load(plugin: str) -> CellPlugins:
    cp = CellPlugins()
    cp.load([plugin])
    return cp


def stage_factory_for(plugin: str, stage: str) -> Callable[[], Stage]:
    """A zero-argument factory for ``plugin``'s ``stage`` implementation (default config)."""
    cp = _load(plugin)
    entries = [e for e in cp.registry if e.stage == stage and e.plugin == plugin]
    if not entries:
        raise LookupError(f"plugin {plugin!r} registers no {stage} stage")
    e = entries[0]
    values = _declared(cp, plugin, stage).get("config")
    if values:
        from cell.core.config import build_config
        cfg = build_config(e.config_cls, dict(values), plugin)
        return lambda: e.create(cfg)
    return e.create


def _declared(cp: CellPlugins, plugin: str, stage: str) -> dict[str, Any]:
    for e in cp.registry:
        if e.stage == stage and e.plugin == plugin:
            return dict(getattr(e.factory, "conformance", {}) or {})
    return {}


TIGHTER: dict[str, Callable[[Any, Any], Any]] = {
    "max_init_seconds": min, "tracking_tolerance": min, "stop_bound_s": min,
}
"""Suite bounds a declaration can only tighten: the declared value counts only as far as it is
stricter than the suite's own (the accuracy bars are held the same way inside the suites)."""


def overrides_for(plugin: str, stage: str) -> dict[str, Any]:
    """The suite attributes ``plugin``'s ``stage`` class declares in its ``conformance``
    (``config`` excluded), with every bound of :data:`TIGHTER` kept at least as strict as the
    suite's and ``scene_seeds`` only extending the suite's scenes (a plugin may add scenes, not
    choose the ones it is judged on)."""
    from cell.core.testing import SUITES

    d = _declared(_load(plugin), plugin, stage)
    d.pop("config", None)
    return tightened(d, SUITES[stage])


def tightened(declared: dict[str, Any], suite: type) -> dict[str, Any]:
    """``declared`` suite attributes with every bound of :data:`TIGHTER` at least as strict as
    ``suite``'s and ``scene_seeds`` extending the suite's own."""
    d = dict(declared)
    for key, pick in TIGHTER.items():
        if key in d and hasattr(suite, key):
            d[key] = pick(d[key], getattr(suite, key))
    if "scene_seeds" in d:
        own = tuple(getattr(suite, "scene_seeds", ()))
        d["scene_seeds"] = own + tuple(s for s in d["scene_seeds"] if s not in own)
    return d


def run_conformance(plugin: str, *, extra_args: list[str] | None = None,
                    scenes: str | None = None) -> tuple[list[dict[str, Any]], int, str]:
    """Run the suites of every stage ``plugin`` registers in a pytest subprocess; ``scenes``:
    the simulator settings of the scenes (``key=value,…``, e.g. ``sensor=d435i``; see
    :data:`~cell.core.testing.scenes.SCENE_SETTINGS_ENV`).

    Returns (results, pytest exit code, pytest output). Each result has ``stage``, ``check``,
    ``status`` (pass, fail, xfail, xpass-strict, skip), ``message`` and ``properties``.
    """
    cp = _load(plugin)
    stages = cp.stages_of(plugin)
    if not stages:
        return [], 5, f"plugin {plugin!r} registers no stage"
    ident = "".join(c if c.isalnum() else "_" for c in plugin)
    classes = "\n".join(_CLASS.format(ident=f"{ident}_{s}", stage=s, plugin=plugin) for s in stages)
    with tempfile.TemporaryDirectory(prefix="cell-conformance-") as tmp:
        test = Path(tmp) / f"test_conformance_{ident}.py"
        test.write_text(textwrap.dedent(_TEMPLATE.format(classes=classes)))
        report = Path(tmp) / "report.json"
        env = dict(os.environ, CELL_CONFORMANCE_REPORT=str(report))
        if scenes:
            from cell.core.testing.scenes import SCENE_SETTINGS_ENV
            env[SCENE_SETTINGS_ENV] = scenes
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", tmp, "-c", os.devnull,
               str(test)] + list(extra_args or [])
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp)
        results = json.loads(report.read_text()) if report.exists() else []
    return results, proc.returncode, proc.stdout + proc.stderr

"""Reference figures for the accuracy checks: the same measurement on the same scenes for the
simulator oracle and for the shipped first-party plugin of the stage, printed beside the figure
of the stage under test (a figure alone says little: 0.6 mean IoU is poor against an oracle's 1.0
and a shipped grounder's 0.99).

The references are plugins found through the registry by name (nothing here imports a plugin);
one that is not installed is left out. Each reference stage is built and set up once per process
and its figures cached per scene set.
"""

from __future__ import annotations

from typing import Any, Callable

import structlog

from cell.core.stages import Stage, StageContext

log = structlog.get_logger(__name__)

REFERENCE_PLUGINS: dict[str, tuple[str, ...]] = {
    "grounding": ("oracle-grounding", "mdetr"),
    "pose": ("oracle-pose", "lanpose"),
}
"""Per stage, the plugins whose figures are printed beside the stage under test: the simulator
oracle (the ceiling of the measurement) and the shipped first-party plugin."""

_STAGES: dict[tuple[str, str], Stage | None] = {}
_FIGURES: dict[tuple[Any, ...], float] = {}


def _reference_stage(stage: str, plugin: str, scenes: Any) -> Stage | None:
    key = (stage, plugin)
    if key not in _STAGES:
        obj: Stage | None = None
        try:
            from cell.core.discovery import CellPlugins
            cp = CellPlugins()
            cp.load([plugin])
            entries = [e for e in cp.registry if e.stage == stage and e.plugin == plugin]
            if entries:
                obj = entries[0].create()
                privileged = getattr(type(obj), "privileged", False)
                obj.setup(StageContext(plugin=f"reference-{plugin}", seed=0,
                                       oracle=scenes.oracle if privileged else None))
        except Exception as exc:  # noqa: BLE001 - a reference that cannot run is left out, not a failure
            log.info("reference plugin not available", plugin=plugin, stage=stage, error=str(exc))
            obj = None
        _STAGES[key] = obj
    return _STAGES[key]


def reference_figures(stage: str, under_test: Stage, scenes: Any, measure: Callable[[Stage], float]) -> dict[str, float]:
    """``{"reference_<plugin>": figure}`` for each reference plugin of ``stage`` other than the
    stage under test's own class, ``measure`` applied to the reference stage on ``scenes``."""
    out: dict[str, float] = {}
    for plugin in REFERENCE_PLUGINS.get(stage, ()):
        ref = _reference_stage(stage, plugin, scenes)
        if ref is None or type(ref) is type(under_test):
            continue
        key = (stage, plugin, tuple(scenes.seeds), tuple(sorted(getattr(scenes, "settings", {}).items())))
        if key not in _FIGURES:
            _FIGURES[key] = round(float(measure(ref)), 4)
        out[f"reference_{plugin.replace('-', '_')}"] = _FIGURES[key]
    return out

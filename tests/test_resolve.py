"""Stage resolution order and its errors."""

import pytest

from cell.core import resolve
from cell.core.discovery import CellPlugins, PluginInfo
from cell.core.errors import PluginError, StageResolutionError, UsageError
from cell.core.resolve import parse_stage_overrides, resolve_stages

ALL = ["toy-driver", "toy-grounding", "toy-pose", "toy-motion"]


def test_named_plugins_resolve_every_stage(toy_plugins):
    cp = CellPlugins()
    cp.load(ALL)
    got = resolve_stages(cp, named=ALL)
    assert {s: e.plugin for s, e in got.items()} == {
        "grounding": "toy-grounding", "pose": "toy-pose", "grasp": "toy-motion", "motion": "toy-motion",
        "driver": "toy-driver"}


def test_two_named_providers_is_ambiguous_until_stage_given(toy_plugins):
    named = ALL + ["nan-pose"]
    cp = CellPlugins()
    cp.load(named)
    with pytest.raises(StageResolutionError) as ei:
        resolve_stages(cp, named=named)
    assert ei.value.candidates == {"pose": ["nan-pose", "toy-pose"]}
    assert "--stage pose=NAME" in str(ei.value)
    got = resolve_stages(cp, named=named, overrides={"pose": "nan-pose"})
    assert got["pose"].plugin == "nan-pose"


def test_config_file_then_single_installed_provider(toy_plugins, monkeypatch):
    cp = CellPlugins()
    cp.load(["toy-driver"])
    got = resolve_stages(cp, named=["toy-driver"], config_stages={"pose": "skew-pose"}, needed=["driver", "pose"])
    assert got["pose"].plugin == "skew-pose"  # loaded on demand from the config's [stages]
    fake = {"toy-pose": PluginInfo("toy-pose", "", None, None, ("pose",))}
    monkeypatch.setattr(resolve, "installed_plugins", lambda: fake)
    cp2 = CellPlugins()
    got = resolve_stages(cp2, named=[], needed=["pose"])
    assert got["pose"].plugin == "toy-pose"


def test_missing_and_several_providers_listed_per_stage(toy_plugins, monkeypatch):
    fake = {"a": PluginInfo("a", "", None, None, ("grasp",)), "b": PluginInfo("b", "", None, None, ("grasp",))}
    monkeypatch.setattr(resolve, "installed_plugins", lambda: fake)
    with pytest.raises(StageResolutionError) as ei:
        resolve_stages(CellPlugins(), named=[], needed=["grasp", "motion"])
    assert ei.value.candidates == {"grasp": ["a", "b"], "motion": []}
    assert "no installed plugin provides it" in str(ei.value)


def test_override_naming_wrong_stage(toy_plugins):
    cp = CellPlugins()
    cp.load(ALL)
    with pytest.raises(PluginError, match="does not provide stage 'pose'"):
        resolve_stages(cp, named=ALL, overrides={"pose": "toy-driver"})


def test_parse_stage_overrides():
    assert parse_stage_overrides(["pose=x"]) == {"pose": "x"}
    with pytest.raises(UsageError, match="unknown stage"):
        parse_stage_overrides(["dance=x"])
    with pytest.raises(UsageError, match="malformed"):
        parse_stage_overrides(["pose"])

"""Entry-point discovery: only named plugins are imported, broken ones are reported."""

import sys

import pytest

from cell.core.discovery import CellPlugins, installed_plugins, parse_plugin_list
from cell.core.errors import PluginError, PluginImportError, UnknownPluginError


def test_listing_reads_metadata_without_importing(toy_plugins):
    for m in [m for m in sys.modules if m.startswith("toy_cell")]:  # imported by an earlier test in this process
        del sys.modules[m]
    infos = installed_plugins()
    assert infos["toy-motion"].stages == ("grasp", "motion")
    assert infos["toy-driver"].distribution == "cell-toy-plugins"
    assert infos["toy-driver"].version == "0.0.1"
    assert not any(m.startswith("toy_cell") for m in sys.modules)


def test_only_named_plugins_are_imported(toy_plugins):
    cp = CellPlugins()
    cp.load(["toy-driver"])
    assert "toy_cell.plugins" in sys.modules
    assert "toy_cell.broken" not in sys.modules and "toy_cell.broken_import" not in sys.modules
    assert cp.stages_of("toy-driver") == ["driver"]


def test_unknown_plugin_lists_known(toy_plugins):
    with pytest.raises(UnknownPluginError) as ei:
        CellPlugins().load(["nope"])
    assert "toy-driver" in str(ei.value) and "nope" in str(ei.value)


def test_broken_import_is_reported_not_raised_raw(toy_plugins):
    cp = CellPlugins()
    cp.load(["toy-pose"])
    with pytest.raises(PluginImportError) as ei:
        cp.load(["broken-import"])
    msg = str(ei.value)
    assert msg.startswith("plugin 'broken-import' failed to import: ModuleNotFoundError")
    assert "(distribution cell-toy-plugins)" in msg
    assert "toy-pose" in cp.loaded  # the others stay usable


def test_invalid_hookimpl_is_reported(toy_plugins):
    with pytest.raises(PluginError, match="invalid hook implementations"):
        CellPlugins().load(["bad-hook"])


def test_duplicate_registration_rejected(toy_plugins):
    cp = CellPlugins()
    cp.load(["toy-pose"])
    with pytest.raises(PluginError, match="registered twice"):
        cp.registry.add("pose", "toy-pose", object)


def test_registry_rejects_unknown_stage():
    from cell.core.registry import StageRegistry
    with pytest.raises(PluginError, match="unknown stage"):
        StageRegistry().add("dance", "x", object)


def test_parse_plugin_list():
    assert parse_plugin_list(" a, b,,a ,c") == ["a", "b", "c"]
    assert parse_plugin_list(None) == []

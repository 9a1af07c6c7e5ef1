"""The names a plugin author needs are importable from ``cell`` itself, are the very objects of
their modules, and ``import cell`` alone imports none of them (the CLI starts fast)."""

from __future__ import annotations

import subprocess
import sys

import pytest

import cell


def test_every_public_name_is_the_object_of_its_module() -> None:
    from cell.core import data, errors, hookspecs, stages

    assert cell.hookimpl is hookspecs.hookimpl
    assert cell.Grounder is stages.Grounder and cell.PoseEstimator is stages.PoseEstimator
    assert cell.GroundingResult is data.GroundingResult and cell.NothingGrounded is errors.NothingGrounded
    for name in cell.__all__:
        assert getattr(cell, name) is not None, name
    assert issubclass(cell.AmbiguousReference, cell.GroundingError)
    from cell.core.testing import GroundingConformance
    assert cell.testing.GroundingConformance is GroundingConformance


def test_an_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'Grounderr'"):
        cell.Grounderr  # noqa: B018


def test_import_cell_is_cheap() -> None:
    code = "import sys, cell; print(sorted(m for m in sys.modules if m.startswith(('cell.core', 'numpy', 'torch'))))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True).stdout
    assert out.strip() == "[]", out

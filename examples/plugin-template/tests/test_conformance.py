"""Run cell's grounding conformance suite against this plugin (pytest picks up the
cell.testing plugin automatically once cell is installed)."""

import pytest

from cell.core.testing import GroundingConformance
from cell_myplugin.grounder import CentreGrounder
from cell_myplugin.plugin import CELL_CONFORMANCE


class TestCentreGrounder(GroundingConformance):
    expected_failures = CELL_CONFORMANCE["grounding"]["expected_failures"]

    @pytest.fixture
    def stage_factory(self):
        return CentreGrounder

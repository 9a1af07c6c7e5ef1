"""The plugin's own conformance test: what a third-party author writes."""

import pytest

from cell.core.testing import GroundingConformance
from cell_colorseg.grounder import ColorSegGrounder
from cell_colorseg.plugin import CELL_CONFORMANCE


class TestColorSeg(GroundingConformance):
    min_iou = CELL_CONFORMANCE["grounding"]["min_iou"]

    @pytest.fixture
    def stage_factory(self):
        return ColorSegGrounder

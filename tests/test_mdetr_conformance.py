"""The shipped mdetr weights pass the grounding conformance suite (skipped without weights)."""

from __future__ import annotations

import pytest

from cell.core.testing import GroundingConformance
from cell.plugins.grounding.mdetr.config import DEFAULT_WEIGHTS
from cell.plugins.grounding.mdetr.grounder import MdetrGrounder

pytestmark = pytest.mark.skipif(not DEFAULT_WEIGHTS.exists(), reason="no shipped mdetr weights")


class TestMdetrGroundingConformance(GroundingConformance):
    min_iou = 0.5

    @pytest.fixture
    def stage_factory(self):
        return MdetrGrounder

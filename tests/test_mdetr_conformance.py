"""The shipped mdetr weights pass the grounding conformance suite (skipped without weights)."""

from __future__ import annotations

import pytest

from cell.core.testing import GroundingConformance
from cell.plugins.grounding.mdetr.config import DEFAULT_WEIGHTS, MdetrConfig
from cell.plugins.grounding.mdetr.grounder import MdetrGrounder

pytestmark = pytest.mark.skipif(not DEFAULT_WEIGHTS.exists(), reason="no shipped mdetr weights")


class TestMdetrGroundingConformance(GroundingConformance):
    min_iou = 0.5
    max_refusals = 0  # the joint role decision recovers scene 102, where the network swaps the roles
    max_init_seconds = 2.0

    @pytest.fixture
    def stage_factory(self):
        # the configuration the plugin ships with: its ambiguity rule included
        return lambda: MdetrGrounder(MdetrConfig())

"""torch Datasets reading ``cell datagen`` folders: :class:`GroundingDataset` (image + caption
+ boxes + spans) and :class:`PoseDataset` (GDR-Net-style zoomed ROIs with XYZ / region /
mask targets, target and base ROI + instruction + assembly pose)."""

from cell.core.datasets.grounding import GroundingDataset, collate_grounding
from cell.core.datasets.pose import PoseDataset

__all__ = ["GroundingDataset", "PoseDataset", "collate_grounding"]

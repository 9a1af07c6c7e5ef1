"""Synthetic training data: ``cell datagen`` writes BOP-format pose data and COCO-format
grounding annotations with referring expressions (see docs/datagen.md)."""

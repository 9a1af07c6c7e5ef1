"""The synthetic dataset format: BOP-format pose data (:mod:`.bop`), COCO-format grounding
annotations with referring expressions (:mod:`.coco`), per-instance ground truth
(:mod:`.annotate`), assembly targets (:mod:`.targets`), validation (:mod:`.check`) and drawing
(:mod:`.show`); see docs/datagen.md. The renderer that writes it (``cell datagen``) belongs to the
simulation plugin."""

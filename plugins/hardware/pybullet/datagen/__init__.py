"""Synthetic training data rendered with the simulated cell (``cell datagen``).

:mod:`.config` holds the generator's settings, :mod:`.randomize` the domain randomisation
(lighting, backgrounds, occluders, photometric noise) and :mod:`.generator` the sharded,
resumable renderer. The dataset format it writes (BOP layout plus COCO grounding files) is the
core's (:mod:`cell.core.datagen`), so any other renderer can write the same folders.
"""

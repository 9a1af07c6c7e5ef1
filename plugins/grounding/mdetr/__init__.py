"""``mdetr``: MDETR (modulated detection transformer) grounding of the target and base blocks.

Importing this package is cheap: torch and the model are imported only inside the modules
that need them (:mod:`.model`, :mod:`.grounder`, :mod:`.train`, …). See docs/mdetr.md.
"""

"""cell-colorseg: a classical grounding baseline plugin for cell."""

"""Entry point of the ``colorseg`` plugin."""

from cell.core.hookspecs import hookimpl

from cell_colorseg.grounder import ColorSegConfig, ColorSegGrounder

CELL_CONFORMANCE = {"grounding": {"min_iou": 0.3}}
"""What this baseline promises to the conformance suite (mean IoU on the rendered scenes)."""


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    """Register the ``colorseg`` grounding stage."""
    registry.add("grounding", "colorseg", ColorSegGrounder, ColorSegConfig)

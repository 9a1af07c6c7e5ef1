"""Entry point: hook implementations of the ``cell`` pluggy project."""

from cell.core.hookspecs import hookimpl

from cell_myplugin.grounder import CentreConfig, CentreGrounder

CELL_CONFORMANCE = {"grounding": {"min_iou": 0.0, "expected_failures": {
    "check_accuracy": "a centre box is not grounding; remove this line once your method works"}}}


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    registry.add("grounding", "myplugin", CentreGrounder, CentreConfig)

"""Entry point: hook implementations of the ``cell`` pluggy project."""

from cell.core.hookspecs import hookimpl

from cell_myplugin.grounder import CentreConfig, CentreGrounder

_PLACEHOLDER = "a centre box ignores the words; remove this line once your method works"
CELL_CONFORMANCE = {"grounding": {"expected_failures": {
    "check_accuracy": _PLACEHOLDER,
    "check_roles_follow_the_words": _PLACEHOLDER,
    "check_target_follows_a_new_referent": _PLACEHOLDER,
    "check_absent_referent_refused": _PLACEHOLDER,
}}}


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    registry.add("grounding", "myplugin", CentreGrounder, CentreConfig)

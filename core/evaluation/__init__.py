"""Evaluations of a stage through its contract, as a user meets it: Table I for grounding
(:mod:`.grounding`) and Table II for pose (:mod:`.pose`). The metrics are :mod:`cell.core.metrics`."""

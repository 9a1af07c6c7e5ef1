"""Plugin module of ``mdetr`` (entry point ``cell.plugins``): registers the grounding stage.

Cheap to import: the grounder module (and torch) are imported when the hook runs.
"""

from __future__ import annotations

from cell.core.hookspecs import hookimpl


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    """Register ``mdetr`` as a grounding stage."""
    from cell.plugins.grounding.mdetr.config import MdetrConfig
    from cell.plugins.grounding.mdetr.grounder import MdetrGrounder

    registry.add("grounding", "mdetr", MdetrGrounder, MdetrConfig)


@hookimpl
def cell_add_commands(groups):  # type: ignore[no-untyped-def]
    """``cell train grounding`` and ``cell train colours``."""
    from cell.plugins.grounding.mdetr import commands
    commands.add_commands(groups)

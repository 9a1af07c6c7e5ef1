"""A plugin whose import fails."""

import cell_this_module_does_not_exist  # noqa: F401

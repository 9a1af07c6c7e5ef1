"""cell: language-instructed robotic assembly with swappable stage plugins.

The repository root is the ``cell`` package; ``cell.core`` holds the data types, stage
contracts, hook specifications and the orchestrator, ``cell.plugins`` the first-party plugins.
"""

from cell._version import __version__

__all__ = ["__version__"]

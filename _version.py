"""Version of the cell distribution (``cell-assembly`` on PyPI)."""

__version__ = "0.1.0"

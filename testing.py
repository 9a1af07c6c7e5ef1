"""``cell.testing``: the conformance suites for stage plugins (see :mod:`cell.core.testing`)."""

from cell.core.testing import *  # noqa: F401,F403
from cell.core.testing import __all__  # noqa: F401

"""A structlog logger that never raises: the real-time threads must not die because the
process's stdout was closed or redirected under them (e.g. by a test runner)."""

from __future__ import annotations

from typing import Any

import structlog


class SafeLogger:
    """Proxy to ``structlog.get_logger(name)`` whose methods swallow I/O errors."""

    def __init__(self, name: str) -> None:
        self._log = structlog.get_logger(name)

    def __getattr__(self, level: str) -> Any:
        fn = getattr(self._log, level)

        def call(*args: Any, **kw: Any) -> None:
            try:
                fn(*args, **kw)
            except (ValueError, OSError):
                pass

        return call


def get_logger(name: str) -> SafeLogger:
    return SafeLogger(name)

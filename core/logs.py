"""structlog set-up: a console renderer on a terminal, JSON lines with ``--log-json``.

Logs go to standard error so that ``--json`` output on standard output stays parseable.
"""

from __future__ import annotations

import logging
import sys
from typing import TextIO, cast

import structlog


class _StderrNow:
    """Writes to whatever ``sys.stderr`` is at the time of writing (tests and embedding
    programs swap it; a stream bound at configure time may be closed later)."""

    def write(self, text: str) -> int:
        return sys.stderr.write(text)

    def flush(self) -> None:
        sys.stderr.flush()


_CURRENT: dict[str, object] = {}


def current_logging() -> dict[str, object]:
    """The arguments of the last :func:`configure_logging` call in this process ({} if none),
    so that a child process can log the same way."""
    return dict(_CURRENT)


def configure_logging(*, json_lines: bool = False, level: str = "warning") -> None:
    """Configure structlog for the CLI. ``level``: debug, info, warning or error."""
    _CURRENT.update(json_lines=json_lines, level=level)
    lvl = getattr(logging, level.upper(), logging.WARNING)
    processors: list = [
        structlog.contextvars.merge_contextvars,
        structlog.processors.add_log_level,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
    ]
    if json_lines:
        processors += [structlog.processors.dict_tracebacks, structlog.processors.JSONRenderer()]
    else:
        processors += [structlog.dev.ConsoleRenderer(colors=sys.stderr.isatty())]
    structlog.configure(
        processors=processors,
        wrapper_class=structlog.make_filtering_bound_logger(lvl),
        logger_factory=structlog.PrintLoggerFactory(file=cast(TextIO, _StderrNow())),
        cache_logger_on_first_use=False,
    )

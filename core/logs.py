"""structlog set-up: a console renderer on a terminal, JSON lines with ``--log-json``.

Logs go to standard error so that ``--json`` output on standard output stays parseable. A line
is written through tqdm, so it appears above a running progress bar instead of breaking it,
and the standard-library loggers of other packages (transformers, pymodbus, ray …) are routed
into structlog, so ``--log-json`` gives JSON for them too.
"""

from __future__ import annotations

import logging
import sys
from typing import TextIO, cast

import structlog


class _StderrNow:
    """Writes to whatever ``sys.stderr`` is at the time of writing (tests and embedding
    programs swap it; a stream bound at configure time may be closed later), whole lines
    through ``tqdm.write`` so that progress bars are redrawn below them."""

    def __init__(self) -> None:
        self._pending = ""

    def write(self, text: str) -> int:
        self._pending += text
        while "\n" in self._pending:
            line, self._pending = self._pending.split("\n", 1)
            try:
                from tqdm import tqdm
                tqdm.write(line, file=sys.stderr)
            except ImportError:  # pragma: no cover - tqdm is a base dependency
                sys.stderr.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        sys.stderr.flush()


class _ToStructlog(logging.Handler):
    """A standard-library logging handler that hands each record to structlog (the logger
    named after the record's logger, its level and message)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = record.getMessage()
        except Exception:  # noqa: BLE001 - a malformed record of another package
            msg = str(record.msg)
        structlog.get_logger(record.name).log(record.levelno, msg, logger=record.name)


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
    root = logging.getLogger()
    root.handlers = [h for h in root.handlers if not isinstance(h, _ToStructlog)] + [_ToStructlog()]
    root.setLevel(max(lvl, logging.INFO))

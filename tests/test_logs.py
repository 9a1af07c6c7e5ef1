"""Logging: JSON lines under --log-json also for other packages' standard-library loggers, and
log lines written above a running progress bar instead of through it."""

from __future__ import annotations

import json
import logging
import sys

import pytest
import structlog

from cell.core.logs import configure_logging


@pytest.fixture(autouse=True)
def _restore_logging():  # type: ignore[no-untyped-def]
    yield
    configure_logging()


def test_stdlib_loggers_become_json_lines(capsys: pytest.CaptureFixture[str]) -> None:
    configure_logging(json_lines=True, level="info")
    logging.getLogger("pymodbus.client").warning("connection %s lost", "tcp")
    structlog.get_logger("cell.test").info("ours", x=1)
    logging.getLogger("quiet.lib").debug("not shown")
    rows = [json.loads(line) for line in capsys.readouterr().err.splitlines()]
    assert rows[0]["event"] == "connection tcp lost" and rows[0]["level"] == "warning"
    assert rows[0]["logger"] == "pymodbus.client"
    assert rows[1] == {**rows[1], "event": "ours", "x": 1}
    assert len(rows) == 2


def test_a_log_line_does_not_break_a_progress_bar(capsys: pytest.CaptureFixture[str]) -> None:
    from tqdm import tqdm

    configure_logging(json_lines=True, level="info")
    bar = tqdm(total=10, file=sys.stderr, ascii=True, dynamic_ncols=False, ncols=60)
    bar.update(3)
    structlog.get_logger("cell.test").info("between")
    bar.close()
    lines = capsys.readouterr().err.replace("\r", "\n").splitlines()
    logged = [line for line in lines if '"event": "between"' in line]
    assert logged and logged[0].startswith("{")  # a whole line, not glued to the bar's text

"""The ``cell.testing`` pytest plugin (entry point ``pytest11``): strict expected failures for
conformance suites and a report of check outcomes."""

from __future__ import annotations

import json
import os
from typing import Any

import pytest

from cell.core.testing.base import StageConformance, _SCENES


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "conformance: a cell stage conformance check")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        cls = getattr(item, "cls", None)
        if cls is None or not issubclass(cls, StageConformance):
            continue
        item.add_marker(pytest.mark.conformance)
        check = item.originalname.removeprefix("test_") if hasattr(item, "originalname") else item.name
        reason = cls.expected_failures.get(check)
        if reason:
            item.add_marker(pytest.mark.xfail(reason=reason, strict=True))


_RESULTS: list[dict[str, Any]] = []


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):  # type: ignore[no-untyped-def]
    outcome = yield
    rep = outcome.get_result()
    cls = getattr(item, "cls", None)
    if cls is None or not issubclass(cls, StageConformance):
        return
    if rep.when == "call" or (rep.when == "setup" and not rep.passed):
        status = "pass" if rep.passed else "fail"
        if hasattr(rep, "wasxfail"):
            status = "xfail" if rep.skipped else "xpass"
        elif rep.skipped:
            status = "skip"
        elif rep.failed and "XPASS(strict)" in str(rep.longrepr):
            status = "xpass-strict"
        msg = ""
        if rep.failed:
            crash = getattr(rep.longrepr, "reprcrash", None)
            msg = (crash.message if crash is not None else str(rep.longrepr)).strip().replace("\n", " ")[:300]
        elif rep.skipped and isinstance(rep.longrepr, tuple):
            msg = str(rep.longrepr[2])[:200]
        _RESULTS.append({"suite": cls.__name__, "stage": cls.stage, "check": item.name.removeprefix("test_"),
                         "status": status, "message": msg, "properties": dict(item.user_properties)})


def pytest_sessionfinish(session: pytest.Session) -> None:
    path = os.environ.get("CELL_CONFORMANCE_REPORT")
    if path:
        with open(path, "w") as fh:
            json.dump(_RESULTS, fh, indent=1, default=str)
    for scenes in _SCENES.values():
        scenes.close()
    _SCENES.clear()

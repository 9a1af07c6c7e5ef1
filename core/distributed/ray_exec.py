"""Fan independent, idempotent jobs out over Ray (an optional extra: ``pip install .[ray]``).

Each job runs as one Ray task. A task whose worker process dies is retried by Ray
(``max_retries``); jobs must therefore be idempotent — dataset shards are written to a
temporary folder and renamed into place, episodes are pure functions of their seed — so a
retry neither loses nor duplicates work. Results come back in job order.
"""

from __future__ import annotations

import os
from typing import Any, Callable, Sequence

import structlog

from cell.core.errors import ConfigError

log = structlog.get_logger(__name__)

KILL_ONCE_ENV = "CELL_FAULT_KILL_WORKER_ONCE"
"""Fault injection for tests: a path; the first task that finds no file there creates it and
kills its own worker process (``os._exit``), as a crashed node would."""


def maybe_kill_worker_once() -> None:
    """Die (once per marker file) when :data:`KILL_ONCE_ENV` asks for it."""
    marker = os.environ.get(KILL_ONCE_ENV)
    if marker and not os.path.exists(marker):
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return
        os.close(fd)
        log.warning("fault injection: killing this worker", pid=os.getpid())
        os._exit(1)


def _import_ray():  # type: ignore[no-untyped-def]
    try:
        import ray
    except ImportError as exc:
        raise ConfigError("--executor ray needs Ray: pip install 'cell-assembly[ray]'") from exc
    return ray


def _call(fn: Callable[[Any], Any], job: Any) -> Any:
    maybe_kill_worker_once()
    return fn(job)


def run_on_ray(fn: Callable[[Any], Any], jobs: Sequence[Any], *, address: str | None = None,
               num_cpus: int | None = None, cpus_per_task: float = 1.0, max_retries: int = 3,
               on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
    """Run ``fn(job)`` for every job as Ray tasks; return the results in job order.

    ``address``: an existing cluster (``ray://host:10001`` or ``auto``); None starts a local
    Ray with ``num_cpus``. ``on_result(index, result)`` is called as tasks finish (progress).
    Environment variables of this process that start with ``CELL_`` are passed to workers.
    """
    ray = _import_ray()
    started = False
    if not ray.is_initialized():
        env = {k: v for k, v in os.environ.items() if k.startswith("CELL_") or k in ("PYTHONPATH",)}
        kw: dict[str, Any] = {"runtime_env": {"env_vars": env}, "log_to_driver": False,
                              "include_dashboard": False, "configure_logging": False}
        if address:
            kw["address"] = address
        else:
            kw["num_cpus"] = num_cpus or os.cpu_count() or 1
        ray.init(**kw)
        started = True
    try:
        remote = ray.remote(num_cpus=cpus_per_task, max_retries=max_retries)(_call)
        refs = [remote.remote(fn, j) for j in jobs]
        index = {r: i for i, r in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:
                i = index[r]
                results[i] = ray.get(r)
                if on_result is not None:
                    on_result(i, results[i])
        return results
    finally:
        if started:
            ray.shutdown()

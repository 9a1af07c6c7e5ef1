"""An evaluation's output folder: append-only, resumable, never overwritten without being asked.

A folder holds ``run.json`` (what was asked: plugins, seeds, settings), ``episodes.jsonl`` (one
row per finished episode, appended and flushed as each ends) and ``summary.json`` (rewritten
atomically after every row, so it always describes exactly the rows present, also after an
interrupt). A non-empty folder is refused unless the caller resumes it (the same ``run.json``;
finished episodes are kept and skipped) or forces a new run (the old folder is moved aside to
``DIR.replaced-<UTC time>``, never deleted).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Callable

from cell.core.errors import UsageError

RUN_FILE = "run.json"
ROWS_FILE = "episodes.jsonl"
SUMMARY_FILE = "summary.json"


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (readers never see a
    partial file)."""
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The complete JSON rows of ``path`` (a line cut short by a kill is left out)."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(d, dict):
            rows.append(d)
    return rows


class RunFolder:
    """The output folder ``out`` of a run described by ``spec`` (JSON-able)."""

    def __init__(self, out: Path, spec: dict[str, Any], *, resume: bool = False, force: bool = False,
                 summarize: Callable[[list[dict[str, Any]]], dict[str, Any]] | None = None) -> None:
        if resume and force:
            raise UsageError("--resume and --force exclude each other")
        self.out = Path(out)
        self.spec = json.loads(json.dumps(spec))
        self.summarize = summarize
        self.moved_to: Path | None = None
        self.rows: list[dict[str, Any]] = []
        if self.out.exists() and not self.out.is_dir():
            raise UsageError(f"--out {self.out} is a file, not a folder")
        busy = self.out.is_dir() and any(self.out.iterdir())
        if busy and force:
            stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
            self.moved_to = self.out.with_name(f"{self.out.name}.replaced-{stamp}")
            os.replace(self.out, self.moved_to)
        elif busy and resume:
            have = self._read_spec()
            if have != self.spec:
                diff = sorted(k for k in set(have) | set(self.spec) if have.get(k) != self.spec.get(k))
                raise UsageError(f"--resume: {self.out} holds a run with other settings ({', '.join(diff)}); "
                                 f"use another --out, or --force to replace it")
            self.rows = read_rows(self.out / ROWS_FILE)
        elif busy:
            n = len(read_rows(self.out / ROWS_FILE))
            raise UsageError(f"--out {self.out} already holds a run ({n} episodes): use --resume to continue it "
                             f"or --force to move it aside and start again")
        elif resume:
            raise UsageError(f"--resume: {self.out} holds no run to continue")
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            write_atomic(self.out / RUN_FILE, json.dumps(self.spec, indent=1) + "\n")
        except OSError as exc:
            raise UsageError(f"cannot write to --out {self.out}: {exc}") from None
        self._fh = (self.out / ROWS_FILE).open("a", encoding="utf-8")
        self._rewrite_rows()
        self._write_summary()

    def _read_spec(self) -> dict[str, Any]:
        try:
            return json.loads((self.out / RUN_FILE).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise UsageError(f"--resume: {self.out} has no readable {RUN_FILE} ({exc}); use --force to replace "
                             f"it") from None

    def _rewrite_rows(self) -> None:
        # drop a line a kill cut short, so that appending continues on a clean line
        self._fh.close()
        write_atomic(self.out / ROWS_FILE, "".join(json.dumps(r) + "\n" for r in self.rows))
        self._fh = (self.out / ROWS_FILE).open("a", encoding="utf-8")

    def done_seeds(self) -> set[int]:
        """Seeds of the episodes already in the folder."""
        return {int(r["seed"]) for r in self.rows if r.get("seed") is not None}

    def add(self, row: dict[str, Any]) -> None:
        """Append one finished episode and rewrite the summary."""
        self.rows.append(row)
        self._fh.write(json.dumps(row) + "\n")
        self._fh.flush()
        self._write_summary()

    def _write_summary(self) -> None:
        if self.summarize is not None:
            write_atomic(self.out / SUMMARY_FILE, json.dumps(self.summarize(self.rows), indent=2) + "\n")

    def finish(self, order: Callable[[dict[str, Any]], Any] | None = None) -> list[dict[str, Any]]:
        """Close the folder; rows in ``order`` (episode order by default) are rewritten once."""
        if order is not None:
            self.rows.sort(key=order)
        self._rewrite_rows()
        self._fh.close()
        self._write_summary()
        return self.rows

    def close(self) -> None:
        """Close the rows file (after an interrupt: what is written stays consistent)."""
        if not self._fh.closed:
            self._fh.close()

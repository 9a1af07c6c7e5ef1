"""Writing command results: JSON on standard output, human tables, result folders."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Sequence, TextIO

from cell.core.config import config_to_jsonable


def emit_json(obj: Any, stream: TextIO | None = None) -> None:
    """Write ``obj`` as one JSON document and a newline to standard output."""
    out = stream or sys.stdout
    out.write(json.dumps(config_to_jsonable(obj), sort_keys=False) + "\n")
    out.flush()


def emit_table(rows: Sequence[Sequence[Any]], header: Sequence[str], stream: TextIO | None = None) -> None:
    """Write a left-aligned text table."""
    out = stream or sys.stdout
    cells = [[str(h) for h in header]] + [["" if c is None else str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for i, r in enumerate(cells):
        out.write("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() + "\n")
        if i == 0:
            out.write("  ".join("-" * w for w in widths) + "\n")


def write_result_dir(out_dir: Path, result: dict[str, Any], resolved_config: dict[str, Any]) -> None:
    """Write ``result.json`` and the resolved ``config.json`` into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "result.json").write_text(json.dumps(config_to_jsonable(result), indent=2))
    (out_dir / "config.json").write_text(json.dumps(config_to_jsonable(resolved_config), indent=2, sort_keys=True))


def check_out_dir(out_dir: Path, *, holds: str, force: bool) -> None:
    """Before any work: refuse (:class:`~cell.core.errors.UsageError`) an ``--out`` folder that
    is a file, that already holds ``holds`` (unless ``force``), or that cannot be written."""
    import tempfile

    from cell.core.errors import UsageError

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out {out_dir} is a file, not a folder")
    if (out_dir / holds).exists() and not force:
        raise UsageError(f"--out {out_dir} already holds a {holds}; choose another folder or add --force to replace it")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out_dir, prefix=".write-check-"):
            pass
    except OSError as exc:
        raise UsageError(f"--out {out_dir} cannot be written: {exc.strerror or exc}") from None


def check_out_file(path: Path, *, force: bool) -> None:
    """Before any work: refuse (:class:`~cell.core.errors.UsageError`) an ``--out`` file that is
    a folder, that exists (unless ``force``), or whose folder cannot be written."""
    import os

    from cell.core.errors import UsageError

    path = Path(path)
    if path.is_dir():
        raise UsageError(f"--out {path} is a folder, not a file")
    if path.exists() and not force:
        raise UsageError(f"--out {path} exists; choose another name or add --force to replace it")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise UsageError(f"--out {path} cannot be written: {parent} is not a writable folder")


def err(message: str) -> None:
    """Write an error line to standard error."""
    sys.stderr.write(f"cell: error: {message}\n")


def say(text: str = "", stream: TextIO | None = None) -> None:
    """Write a line of human-readable output to standard output."""
    out = stream or sys.stdout
    out.write(text + "\n")

"""Blender's Python module at run time: importing it (with the install command when it is
missing), keeping its console output off the CLI's stdout, and starting every image from an
empty scene (so an image never depends on what the process rendered before)."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from typing import Any, Iterator

import structlog

from cell.core.datagen.errors import DatagenError

log = structlog.get_logger(__name__)

_BPY: Any = None


class MissingBlenderError(DatagenError):
    """``--renderer blender`` without Blender's Python module ``bpy`` installed."""


NUMPY_NOTE = ("; bpy 5.0.1 pins numpy<2, so beside numpy 2 install it with: "
              'pip install --no-deps "bpy==5.0.1" cython zstandard')
"""Added to the install hint: how to install bpy without pip replacing the environment's numpy."""


def _missing(exc: ModuleNotFoundError) -> MissingBlenderError:
    from cell.core.extras import missing_dependency_hint
    hint = missing_dependency_hint(exc) or ' (install it with: pip install "cell-assembly[photoreal]")'
    return MissingBlenderError(f"the blender renderer needs Blender's Python module bpy: {exc}{hint}{NUMPY_NOTE}")


@contextlib.contextmanager
def captured_output() -> Iterator[list[str]]:
    """Send what C code writes to file descriptors 1 and 2 into a temporary file for the
    duration (Blender prints render logs and ``Saved: …`` lines there, which would corrupt
    ``--json`` output); yields a list that receives the captured lines afterwards."""
    lines: list[str] = []
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as sink:
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield lines
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            lines.extend(sink.read().decode("utf-8", "replace").splitlines())


def load_bpy() -> Any:
    """Import ``bpy`` once per process (its start-up messages are logged at debug level, not
    printed). Raises :class:`MissingBlenderError` naming the install command when it is missing."""
    global _BPY
    if _BPY is not None:
        return _BPY
    try:
        with captured_output() as lines:
            import bpy
    except ModuleNotFoundError as exc:
        raise _missing(exc) from exc
    log.debug("bpy imported", version=bpy.app.version_string, messages=len(lines))
    _BPY = bpy
    return bpy


def require_bpy() -> None:
    """Raise :class:`MissingBlenderError` when ``bpy`` is not installed, without importing it (a
    process that forks render workers must not have started Blender's threads)."""
    import importlib.util
    try:
        found = _BPY is not None or importlib.util.find_spec("bpy") is not None
        if not found:
            raise ModuleNotFoundError("No module named 'bpy'", name="bpy")
    except ModuleNotFoundError as exc:
        raise _missing(exc) from exc


def fresh_scene(bpy: Any) -> Any:
    """Reset Blender to an empty file and return its scene."""
    with captured_output():
        bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene

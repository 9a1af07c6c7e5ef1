"""Typed errors of the data generator."""

from __future__ import annotations

import errno

from cell.core.errors import CellError


class DatagenError(CellError):
    """The dataset cannot be written or read as asked (bad folder, no space, no permission,
    mismatching metadata)."""


def describe_os_error(exc: OSError, where: str) -> DatagenError:
    """A clear :class:`DatagenError` for an OS error raised while writing ``where``."""
    if exc.errno == errno.ENOSPC or exc.errno == errno.EDQUOT:
        return DatagenError(f"no space left on the device while writing {where}; free some space and rerun "
                            f"(finished shards are kept and skipped)")
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return DatagenError(f"no permission to write {where} ({exc.strerror}); choose another --out")
    return DatagenError(f"cannot write {where}: {exc}")

"""Verified weights files: a content hash of the tensors in the metadata, checked on load.

Every trained stage stores its weights as safetensors. :func:`tensor_digest` hashes the tensors
(names, dtypes, shapes and bytes, in name order); writers put it in the metadata under
:data:`DIGEST_KEY`, and :func:`verify_tensors` recomputes it on load and checks that every
floating-point tensor is finite. A flipped bit, a truncated or edited file is refused with a
:class:`~cell.core.errors.WeightsError` naming the file, never loaded into a model that then
answers nonsense.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import structlog

from cell.core.errors import WeightsError

log = structlog.get_logger(__name__)

DIGEST_KEY = "content_sha256"
"""Metadata key of the tensors' digest."""


def _as_numpy(t: Any) -> np.ndarray:
    if hasattr(t, "detach"):  # a torch tensor
        t = t.detach().cpu()
        if str(t.dtype) == "torch.bfloat16":
            t = t.float()
        return t.contiguous().numpy()
    return np.ascontiguousarray(t)


def tensor_digest(tensors: Mapping[str, Any]) -> str:
    """SHA-256 (hex) over the tensors' names, dtypes, shapes and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(tensors):
        a = _as_numpy(tensors[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(tuple(a.shape) or (1,)).encode())  # a 0-d tensor reads as shape (1,) in some loaders
        h.update(a.tobytes())
    return h.hexdigest()


def verify_tensors(tensors: Mapping[str, Any], metadata: Mapping[str, str], path: str | Path) -> None:
    """Refuse (:class:`WeightsError`) tensors whose digest differs from the one in ``metadata``
    or that hold NaN or infinity. A file without a digest (written before digests) is checked
    for finiteness only, and a warning says so."""
    for name, t in tensors.items():
        a = _as_numpy(t)
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise WeightsError(f"weights file {path}: tensor {name!r} holds NaN or infinity (the file is corrupt)")
    want = metadata.get(DIGEST_KEY)
    if want is None:
        log.warning("weights file carries no content digest; checked for finite values only", path=str(path))
        return
    got = tensor_digest(tensors)
    if got != want:
        raise WeightsError(f"weights file {path} is corrupt: its tensors do not match the content digest in its "
                           f"metadata ({got[:12]}… ≠ {want[:12]}…); restore or retrain it")


def stamp_digest(path: str | Path) -> str:
    """Write the tensors' digest into the metadata of the safetensors file ``path`` (tensors
    and other metadata unchanged; atomic rename); returns the digest."""
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    path = Path(path)
    tensors = load_file(str(path))  # torch keeps 0-d tensors 0-d
    with safe_open(str(path), framework="pt") as f:
        meta = dict(f.metadata() or {})
    verify_tensors(tensors, {k: v for k, v in meta.items() if k != DIGEST_KEY}, path)
    meta[DIGEST_KEY] = tensor_digest(tensors)
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata=meta)
    tmp.replace(path)
    return meta[DIGEST_KEY]


def load_verified(path: str | Path, what: str, train_hint: str) -> tuple[dict[str, Any], dict[str, str]]:
    """(tensors, metadata) of the safetensors file ``path``, checked by :func:`verify_tensors`.
    :class:`~cell.core.errors.WeightsError` names ``what`` the file should hold and how to make
    it (``train_hint``, e.g. "cell train reader") when it is missing, and says so when it cannot
    be read."""
    from safetensors import safe_open
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"{what} weights {path} not found (train them: {train_hint})")
    try:
        tensors = load_file(str(path))
        with safe_open(str(path), framework="pt") as f:
            meta = dict(f.metadata() or {})
    except Exception as exc:  # noqa: BLE001 - a corrupt file, whatever safetensors says
        raise WeightsError(f"{path} cannot be read as safetensors: {exc}") from None
    verify_tensors(tensors, meta, path)
    return tensors, meta


def source_commit() -> str:
    """The short HEAD commit of the repository this code runs from, or "unknown" (an installed
    copy, no git): the training record every weights file carries."""
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"

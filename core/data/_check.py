"""Validation helpers shared by the data types: each raises :class:`ValidationError`."""

from __future__ import annotations

from typing import Any

import numpy as np

from cell.core.errors import ValidationError


def frozen_array(value: Any, name: str, *, shape: tuple[int | None, ...] | None = None,
                 dtype: Any = np.float64, finite: bool = True) -> np.ndarray:
    """Copy ``value`` into a read-only array of ``dtype``, checking ``shape`` (None = any size)."""
    try:
        arr = np.array(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name} cannot be converted to {np.dtype(dtype).name}: {exc}", field=name) from None
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, arr.shape)):
            want = "×".join("N" if s is None else str(s) for s in shape)
            raise ValidationError(f"{name} must have shape {want}, got {arr.shape}", field=name, value=arr.shape)
    if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ValidationError(f"{name} contains NaN or inf", field=name)
    arr.setflags(write=False)
    return arr


def finite_float(value: Any, name: str, *, lo: float | None = None, hi: float | None = None) -> float:
    """``value`` as a finite float inside ``[lo, hi]``."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{name} must be a number, got {value!r}", field=name, value=value) from None
    if not np.isfinite(f):
        raise ValidationError(f"{name} must be finite, got {f}", field=name, value=f)
    if lo is not None and f < lo:
        raise ValidationError(f"{name} must be ≥ {lo}, got {f}", field=name, value=f)
    if hi is not None and f > hi:
        raise ValidationError(f"{name} must be ≤ {hi}, got {f}", field=name, value=f)
    return f

"""Weights files carry a digest of their tensors and are refused when damaged: a flipped bit, a
NaN, or a file that is no weights file gives a WeightsError naming the file (mdetr, lanpose and
the colour classifier alike), never a model that answers nonsense."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from cell.core.errors import WeightsError
from cell.core.weights import DIGEST_KEY, stamp_digest, tensor_digest, verify_tensors
from cell.plugins.grounding.mdetr.colours import DEFAULT_COLOUR_WEIGHTS, ColourClassifier
from cell.plugins.grounding.mdetr.config import DEFAULT_WEIGHTS as MDETR_WEIGHTS

LANPOSE_WEIGHTS = Path(__file__).parents[1] / "plugins" / "pose" / "lanpose" / "weights" / "lanpose.safetensors"


def _loaders():  # type: ignore[no-untyped-def]
    from cell.plugins.grounding.mdetr.checkpoint import load_weights
    from cell.plugins.pose.lanpose.weights import load_model
    return [(MDETR_WEIGHTS, load_weights), (LANPOSE_WEIGHTS, load_model), (DEFAULT_COLOUR_WEIGHTS, ColourClassifier.load)]


def _flip_a_bit(src: Path, dst: Path) -> None:
    """Copy ``src`` with one bit flipped in the middle of its tensor bytes (past the header)."""
    data = bytearray(src.read_bytes())
    header = int.from_bytes(data[:8], "little")
    k = 8 + header + (len(data) - 8 - header) // 2
    data[k] ^= 0x10
    dst.write_bytes(bytes(data))


@pytest.mark.parametrize("i", range(3))
def test_shipped_weights_carry_a_digest_and_load(i: int) -> None:
    from safetensors import safe_open

    path, load = _loaders()[i]
    with safe_open(str(path), framework="np") as f:
        assert DIGEST_KEY in (f.metadata() or {}), f"{path.name} carries no content digest"
    load(path)


@pytest.mark.parametrize("i", range(3))
def test_a_flipped_bit_is_refused(i: int, tmp_path: Path) -> None:
    path, load = _loaders()[i]
    bad = tmp_path / path.name
    _flip_a_bit(path, bad)
    with pytest.raises(WeightsError, match=str(bad.name)):
        load(bad)


@pytest.mark.parametrize("i", range(3))
def test_a_file_that_is_no_weights_file_is_refused(i: int, tmp_path: Path) -> None:
    path, load = _loaders()[i]
    bad = tmp_path / path.name
    bad.write_bytes(b"not a safetensors file at all")
    with pytest.raises(WeightsError):
        load(bad)
    with pytest.raises(WeightsError):
        load(tmp_path / "missing.safetensors")


def test_a_nan_is_refused_even_with_a_matching_digest(tmp_path: Path) -> None:
    t = {"w": np.array([1.0, np.nan], np.float32)}
    with pytest.raises(WeightsError, match="NaN"):
        verify_tensors(t, {DIGEST_KEY: tensor_digest(t)}, tmp_path / "x.safetensors")


def test_stamping_keeps_tensors_and_metadata(tmp_path: Path) -> None:
    from safetensors import safe_open
    from safetensors.numpy import load_file, save_file

    p = tmp_path / "w.safetensors"
    save_file({"a": np.arange(4, dtype=np.float32)}, str(p), metadata={"format": "x"})  # numpy writer, torch stamp
    digest = stamp_digest(p)
    with safe_open(str(p), framework="np") as f:
        assert f.metadata() == {"format": "x", DIGEST_KEY: digest}
    assert np.array_equal(load_file(str(p))["a"], np.arange(4, dtype=np.float32))
    shutil.copy(p, tmp_path / "copy.safetensors")
    verify_tensors(load_file(str(tmp_path / "copy.safetensors")), {DIGEST_KEY: digest}, "copy")

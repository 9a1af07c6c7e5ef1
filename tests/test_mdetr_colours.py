"""The learned block-colour classifier (plugins/grounding/mdetr/colours.py): trained by
``cell train colours`` on datagen masks, it names block colours on both sensor models, and a
file that is not one is refused."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cell.core.errors import WeightsError
from cell.plugins.grounding.mdetr.colours import (CLASSES, DEFAULT_COLOUR_WEIGHTS, ColourClassifier, block_accuracy,
                                                  image_reference, pixel_features)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> dict[str, Path]:
    out = {}
    for sensor in ("ideal", "d435i"):
        d = tmp_path_factory.mktemp(sensor)
        subprocess.run([sys.executable, "-m", "cell.core.cli.main", "datagen", "--out", str(d / "data"), "--images", "6",
                        "--split", "val", "--seed", "424242", "--shard-size", "6", "--sensor", sensor, "--no-progress"],
                       check=True, capture_output=True, timeout=600)
        out[sensor] = d / "data"
    return out


def test_features_are_relative_to_the_image() -> None:
    px = np.array([[200, 30, 30], [100, 15, 15]], np.uint8)
    f = pixel_features(px, np.array([100.0, 100.0, 100.0]))
    assert f.shape == (2, 9) and np.allclose(f[0, 6:], f[1, 6:], atol=1e-6)  # same chromaticity
    assert np.allclose(image_reference(np.full((40, 40, 3), 77, np.uint8)), 77.0)


@pytest.mark.skipif(not DEFAULT_COLOUR_WEIGHTS.exists(), reason="no shipped colour weights")
@pytest.mark.parametrize("sensor", ["ideal", "d435i"])
def test_shipped_classifier_names_block_colours(scenes, sensor: str) -> None:
    res = block_accuracy(ColourClassifier.load().labels, scenes[sensor])
    assert res["blocks"] >= 10 and res["accuracy"] >= 0.95, res


def test_cell_train_colours_writes_a_classifier(scenes, tmp_path) -> None:
    out = tmp_path / "colours.safetensors"
    r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "train", "colours", "--data",
                        f"{scenes['ideal']},{scenes['d435i']}", "--out", str(out), "--epochs", "2",
                        "--val-data", str(scenes["ideal"])], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    clf = ColourClassifier.load(out)
    p = clf.probabilities(np.array([[200, 30, 30]], np.uint8), np.array([120.0, 110.0, 100.0]))
    assert p.shape == (1, len(CLASSES)) and abs(float(p.sum()) - 1.0) < 1e-5


def test_a_file_that_is_no_classifier_is_refused(tmp_path) -> None:
    from safetensors.numpy import save_file

    with pytest.raises(WeightsError, match="not found"):
        ColourClassifier.load(tmp_path / "missing.safetensors")
    bad = tmp_path / "bad.safetensors"
    save_file({"x": np.zeros(3, np.float32)}, str(bad))
    with pytest.raises(WeightsError, match="not a colour classifier"):
        ColourClassifier.load(bad)

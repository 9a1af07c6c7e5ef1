"""The conformance scenes from a simulated cell set up like a real one: the simulator's driver
settings (``--scenes sensor=d435i``) reach the scenes the suites judge a stage on."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.errors import UsageError
from cell.core.testing.scenes import SCENE_SETTINGS_ENV, ConformanceScenes, scene_settings_from_env


def test_settings_are_read_as_key_value_pairs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(SCENE_SETTINGS_ENV, "sensor=d435i, max_blocks=5")
    assert scene_settings_from_env() == {"sensor": "d435i", "max_blocks": 5}
    monkeypatch.setenv(SCENE_SETTINGS_ENV, "")
    assert scene_settings_from_env() == {}
    monkeypatch.setenv(SCENE_SETTINGS_ENV, "sensor")
    with pytest.raises(UsageError, match="key=value"):
        scene_settings_from_env()


def test_d435i_scenes_have_the_sensors_depth() -> None:
    """The same seed's scene with the D435i model: holes and 1 mm units where the ideal scene
    has exact depth everywhere on the table."""
    ideal = ConformanceScenes((101,)).first().observation.depth
    real = ConformanceScenes((101,), settings={"sensor": "d435i"}).first().observation.depth
    assert ideal is not None and real is not None and ideal.shape == real.shape
    assert float((ideal == 0).mean()) < 0.01 < float((real == 0).mean())
    mm = real[real > 0] * 1000.0
    assert np.allclose(mm, np.round(mm), atol=1e-3)
    both = (real > 0) & (ideal > 0)
    assert float(np.abs(real[both] - ideal[both]).max()) > 0.001  # noise beyond the 1 mm rounding

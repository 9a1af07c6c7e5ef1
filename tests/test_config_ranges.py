"""Config values outside their range are usage errors (exit 2, one line naming the key and the
range) when the config is read, before any simulation or motion."""

from __future__ import annotations

import subprocess
import sys

import pytest

from cell.core.errors import ConfigError
from cell.plugins.hardware.pybullet.driver import PyBulletConfig


SIM = "oracle-grounding,oracle-pose,pinocchio,pybullet"


@pytest.mark.parametrize("plugins, setting, words", [
    (SIM, "pybullet.physics_dt=0", "physics_dt must be in (0"),
    (SIM, "pybullet.settle_time=-5", "settle_time must be ≥ 0"),
    (SIM, "pybullet.velocity_scale=5", "velocity_scale must be in (0, 1]"),
    (SIM, "pybullet.min_blocks=9", "min_blocks ≤ max_blocks"),
    (SIM, "pybullet.sensor='d415'", "sensor must be one of"),
    ("mdetr,oracle-pose,pinocchio,pybullet", "mdetr.ambiguity_ratio=0", "ambiguity_ratio must be positive"),
    ("mdetr,oracle-pose,pinocchio,pybullet", "mdetr.min_score=-0.1", "min_score must be in [0, 1]"),
    ("mdetr,oracle-pose,pinocchio,pybullet", "mdetr.num_threads=-2", "num_threads must be 0"),
])
def test_out_of_range_values_are_usage_errors(plugins: str, setting: str, words: str) -> None:
    r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "run", "--plugins", plugins, "--set", setting],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("field, value, words", [
    ("velocity_scale", 1.5, "velocity_scale must be in (0, 1]"),
    ("position_margin", -0.01, "position_margin must be ≥ 0"),
    ("frame_timeout", 0.0, "frame_timeout must be positive"),
    ("robotiq_id", 0, "robotiq_id must be a Modbus unit id"),
    ("sim_port", 70000, "sim_port 70000 out of range"),
])
def test_the_iiwa_driver_refuses_values_out_of_range(field: str, value: float, words: str) -> None:
    from cell.plugins.hardware.iiwa.driver import IiwaConfig

    IiwaConfig().validate()
    with pytest.raises(ConfigError, match=words.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        IiwaConfig(**{field: value}).validate()


def test_the_defaults_and_edges_are_accepted() -> None:
    PyBulletConfig()
    PyBulletConfig(velocity_scale=1.0, settle_time=0.0, min_blocks=2, max_blocks=2, physics_dt=0.005)
    with pytest.raises(ConfigError):
        PyBulletConfig(physics_dt=0.01)  # longer than the control period

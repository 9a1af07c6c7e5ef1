"""Config files, ``--set`` overrides and validation against config dataclasses."""

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import pytest

from cell.core.config import build_config, find_config, load_config, parse_override
from cell.core.errors import ConfigError


@dataclass(frozen=True)
class Cfg:
    threshold: float = 0.5
    steps: int = 10
    gui: bool = False
    name: str = "x"
    mode: Literal["fast", "slow"] = "fast"
    size: tuple[int, int] = (640, 480)
    weights: Optional[Path] = None


def test_parse_override_values():
    assert parse_override("mdetr.threshold=0.7") == ("mdetr", "threshold", 0.7)
    assert parse_override("p.gui=true") == ("p", "gui", True)
    assert parse_override("p.size=[1, 2]") == ("p", "size", [1, 2])
    assert parse_override("p.name=hello world") == ("p", "name", "hello world")


@pytest.mark.parametrize("bad", ["nodot=1", "noequals", ".key=1", "sec.=1", "sec.k ey=1"])
def test_malformed_override(bad):
    with pytest.raises(ConfigError, match="malformed --set"):
        parse_override(bad)


def test_build_config_coerces_and_validates():
    c = build_config(Cfg, {"threshold": 1, "size": [320, 240], "weights": "w.safetensors", "mode": "slow"}, "p")
    assert c.threshold == 1.0 and c.size == (320, 240) and c.weights == Path("w.safetensors")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) nope; valid keys: threshold, steps"):
        build_config(Cfg, {"nope": 1}, "p")
    with pytest.raises(ConfigError, match="expected an integer"):
        build_config(Cfg, {"steps": 1.5}, "p")
    with pytest.raises(ConfigError, match="not one of"):
        build_config(Cfg, {"mode": "medium"}, "p")
    with pytest.raises(ConfigError, match="true or false"):
        build_config(Cfg, {"gui": "maybe"}, "p")
    with pytest.raises(ConfigError, match="finite"):
        build_config(Cfg, {"threshold": float("nan")}, "p")


def test_config_files(tmp_path):
    (tmp_path / "cell.toml").write_text('plugins = ["a", "b"]\n[stages]\ngrasp = "g"\n[a]\nx = 1\n')
    raw = load_config(find_config(tmp_path))
    assert raw.plugins == ["a", "b"] and raw.stages == {"grasp": "g"} and raw.sections == {"a": {"x": 1}}
    other = tmp_path / "o"
    other.mkdir()
    (other / "pyproject.toml").write_text('[project]\nname="x"\n[tool.cell]\nplugins = "c,d"\n')
    assert load_config(find_config(other)).plugins == ["c", "d"]
    (other / "bad.toml").write_text("plugins = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(other / "bad.toml")
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(other / "missing.toml")

"""Configuration: ``cell.toml`` (or ``[tool.cell]`` in ``pyproject.toml``), one section per
plugin validated against its config dataclass, and ``--set section.key=value`` overrides.

File layout::

    plugins = ["mdetr", "lanpose", "pybullet"]   # like --plugins
    [stages]                                      # like --stage
    grasp = "pinocchio"
    [pybullet]                                    # section of plugin `pybullet`
    gui = false
"""

from __future__ import annotations

import dataclasses
import json
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cell.core.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

RESERVED = ("plugins", "stages")


@dataclass
class RawConfig:
    """The configuration as read: ``plugins`` (names), ``stages`` (stage → plugin), the
    per-section key/value tables, and the file it came from (None when none was found)."""

    plugins: list[str] = field(default_factory=list)
    stages: dict[str, str] = field(default_factory=dict)
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)
    source: Path | None = None


def find_config(start: Path | None = None) -> Path | None:
    """``cell.toml`` in ``start`` (default: the working directory), else a ``pyproject.toml``
    there with a ``[tool.cell]`` table, else None."""
    d = Path(start or Path.cwd())
    if (d / "cell.toml").is_file():
        return d / "cell.toml"
    pp = d / "pyproject.toml"
    if pp.is_file():
        try:
            if "cell" in tomllib.loads(pp.read_text()).get("tool", {}):
                return pp
        except tomllib.TOMLDecodeError:
            return None
    return None


def load_config(path: Path | None) -> RawConfig:
    """Read ``path`` (a ``cell.toml`` or a ``pyproject.toml``); an empty config for None."""
    if path is None:
        return RawConfig()
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
    if Path(path).name == "pyproject.toml":
        data = data.get("tool", {}).get("cell", {})
    raw = RawConfig(source=Path(path))
    plugins = data.get("plugins", [])
    if isinstance(plugins, str):
        plugins = [p.strip() for p in plugins.split(",") if p.strip()]
    if not isinstance(plugins, list) or not all(isinstance(p, str) for p in plugins):
        raise ConfigError(f"{path}: 'plugins' must be a list of plugin names")
    raw.plugins = list(plugins)
    stages = data.get("stages", {})
    if not isinstance(stages, dict) or not all(isinstance(v, str) for v in stages.values()):
        raise ConfigError(f"{path}: [stages] must map stage names to plugin names")
    raw.stages = dict(stages)
    for key, value in data.items():
        if key in RESERVED:
            continue
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: top-level key {key!r} must be a [section] table")
        raw.sections[key] = dict(value)
    return raw


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse ``section.key=value`` into (section, key, value).

    The value is read as a TOML value (``3``, ``0.5``, ``true``, ``[1, 2]``, ``"text"``);
    anything that is not valid TOML is taken as a plain string. Raises :class:`ConfigError`
    for a missing ``=``, a missing section or key, or an empty name.
    """
    if "=" not in text:
        raise ConfigError(f"malformed --set {text!r}: expected section.key=value")
    lhs, rhs = text.split("=", 1)
    lhs = lhs.strip()
    if "." not in lhs:
        raise ConfigError(f"malformed --set {text!r}: the key must be written section.key")
    section, key = lhs.split(".", 1)
    if not section or not key or not key.replace("_", "a").isalnum():
        raise ConfigError(f"malformed --set {text!r}: section and key must be non-empty names")
    rhs = rhs.strip()
    try:
        value = tomllib.loads(f"v = {rhs}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs
    return section, key, value


def apply_overrides(raw: RawConfig, overrides: list[str]) -> RawConfig:
    """Apply ``--set`` strings to ``raw`` (in place) and return it."""
    for text in overrides:
        section, key, value = parse_override(text)
        raw.sections.setdefault(section, {})[key] = value
    return raw


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"{where}: {value!r} does not match {tp}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(map(repr, args))}")
        return value
    if origin in (tuple, list):
        if isinstance(value, str):
            value = [v.strip() for v in value.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
            return tuple(_coerce(v, a, where) for v, a in zip(value, args))
        inner = args[0] if args else Any
        seq = [_coerce(v, inner, where) for v in value]
        return tuple(seq) if origin is tuple else seq
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return dict(value)
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false", "yes", "no", "1", "0"):
            return value.lower() in ("true", "yes", "1")
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        f = float(value)
        if not np.isfinite(f):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return f
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected text, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, (str, Path)):
            raise ConfigError(f"{where}: expected a path, got {value!r}")
        return Path(value)
    return value


def build_config(config_cls: type, values: dict[str, Any], section: str) -> Any:
    """Instantiate ``config_cls`` (a dataclass) from ``values``, checking every key exists
    and every value has the field's type. Raises :class:`ConfigError` naming the section,
    the key and the valid keys."""
    hints = typing.get_type_hints(config_cls)
    names = [f.name for f in dataclasses.fields(config_cls) if f.init]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ConfigError(f"[{section}]: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(names) or '(none)'}")
    kwargs = {k: _coerce(v, hints.get(k, Any), f"[{section}] {k}") for k, v in values.items()}
    try:
        return config_cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"[{section}]: {exc}") from None


def config_to_jsonable(obj: Any) -> Any:
    """A JSON-friendly view of config instances (dataclasses, paths, tuples, arrays)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: config_to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): config_to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [config_to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return obj


def write_resolved(path: Path, resolved: dict[str, Any]) -> None:
    """Write the resolved config as JSON to ``path``."""
    Path(path).write_text(json.dumps(config_to_jsonable(resolved), indent=2, sort_keys=True))


class ConfigSections:
    """Config sections plugins declare through ``cell_add_config_sections``."""

    def __init__(self) -> None:
        self.sections: dict[str, type] = {}

    def add(self, name: str, config_cls: type) -> None:
        """Declare section ``[name]`` validated against the dataclass ``config_cls``."""
        if not dataclasses.is_dataclass(config_cls):
            raise ConfigError(f"config section {name!r}: {config_cls!r} is not a dataclass")
        if name in self.sections and self.sections[name] is not config_cls:
            raise ConfigError(f"config section {name!r} declared twice")
        self.sections[name] = config_cls

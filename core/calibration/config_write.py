"""Write a hand-eye calibration into the config file the drivers read.

The driver's section (``[iiwa]``, ``[pybullet]``; ``[tool.cell.NAME]`` in a pyproject.toml)
gets ``hand_eye = [16 numbers]`` (T_flange_cam, row-major, metres) with a comment line above
saying when and how it was measured. The rest of the file (comments, order) is kept; an
existing ``hand_eye`` (one line or a multi-line array) is replaced; a missing section is
appended. The result is parsed back and checked before the file is replaced (atomically, the
old file kept as ``NAME.bak``).
"""

from __future__ import annotations

import datetime as _dt
import re
import sys
from pathlib import Path

import numpy as np

from cell.core.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_MARK = "# hand_eye: cell calibrate hand-eye"


def format_hand_eye(T: np.ndarray) -> str:
    """``hand_eye = [...]`` for a 4×4 ``T`` (9 significant digits: sub-micrometre)."""
    vals = ", ".join(f"{float(v):.9g}" for v in np.asarray(T, dtype=np.float64).reshape(-1))
    return f"hand_eye = [{vals}]"


def _section_header(line: str) -> str | None:
    m = re.match(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$", line)
    return m.group(1).replace('"', "").replace(" ", "") if m else None


def write_hand_eye(path: Path, section: str, T_flange_cam: np.ndarray, *, note: str = "") -> Path:
    """Set ``hand_eye`` in ``[section]`` of ``path`` (created when missing) and return the path."""
    path = Path(path)
    table = f"tool.cell.{section}" if path.name == "pyproject.toml" else section
    text = path.read_text() if path.exists() else ""
    lines = text.splitlines()
    stamp = _dt.datetime.now().isoformat(timespec="seconds")
    comment = f"{_MARK} {stamp}" + (f", {note}" if note else "")
    new = [comment, format_hand_eye(T_flange_cam)]
    start = next((i for i, ln in enumerate(lines) if _section_header(ln) == table), None)
    if start is None:
        if lines and lines[-1].strip():
            lines.append("")
        lines += [f"[{table}]"] + new
    else:
        end = next((i for i in range(start + 1, len(lines)) if _section_header(lines[i]) is not None), len(lines))
        key = next((i for i in range(start + 1, end) if re.match(r"^\s*hand_eye\s*=", lines[i])), None)
        if key is None:
            ins = end
            while ins > start + 1 and not lines[ins - 1].strip():
                ins -= 1
            lines[ins:ins] = new
        else:
            stop = key
            depth = lines[key].split("#", 1)[0].count("[") - lines[key].split("#", 1)[0].count("]")
            while depth > 0 and stop + 1 < end:
                stop += 1
                seg = lines[stop].split("#", 1)[0]
                depth += seg.count("[") - seg.count("]")
            first = key - 1 if key - 1 > start and lines[key - 1].startswith(_MARK) else key
            lines[first:stop + 1] = new
    out = "\n".join(lines) + "\n"
    try:
        data = tomllib.loads(out)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"could not update {path} automatically ({exc}); add to [{table}]: "
                          f"{format_hand_eye(T_flange_cam)}") from None
    node = data
    for part in table.split("."):
        node = node.get(part, {})
    got = np.array(node.get("hand_eye", []), dtype=np.float64)
    if got.shape != (16,) or not np.allclose(got, np.asarray(T_flange_cam).reshape(-1), atol=1e-8):
        raise ConfigError(f"could not update {path} automatically; add to [{table}]: {format_hand_eye(T_flange_cam)}")
    if path.exists():
        path.with_name(path.name + ".bak").write_text(text)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(out)
    tmp.replace(path)
    return path

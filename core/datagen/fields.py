"""The fields every record of a cell dataset must carry, and a check that names what is wrong.

Each rule is ``field → kind`` with kinds ``int`` (an integer), ``num`` (a finite number),
``pos`` (a positive number), ``str``, ``list``, ``dict``, or ``nums:N`` / ``ints:N`` (a list of
N numbers / integers). :func:`missing_fields` returns messages of the form
``"<file> <where>: field <name> <what is wrong>"``.
"""

from __future__ import annotations

import math
from typing import Any

SCENE_CAMERA: dict[str, str] = {"cam_K": "nums:9", "depth_scale": "pos", "cam_R_w2c": "nums:9", "cam_t_w2c": "nums:3"}
"""One image of ``scene_camera.json``."""
SCENE_GT: dict[str, str] = {"cam_R_m2c": "nums:9", "cam_t_m2c": "nums:3", "obj_id": "int"}
"""One instance of ``scene_gt.json``."""
SCENE_GT_INFO: dict[str, str] = {"bbox_obj": "ints:4", "bbox_visib": "ints:4", "px_count_all": "int",
                                 "px_count_valid": "int", "px_count_visib": "int", "visib_fract": "num"}
"""One instance of ``scene_gt_info.json``."""
GROUNDING_FILE: dict[str, str] = {"images": "list", "annotations": "list", "categories": "list"}
"""The top level of ``grounding_<split>.json`` (COCO)."""
GROUNDING_IMAGE: dict[str, str] = {"id": "int", "file_name": "str", "caption": "str", "scene_id": "int", "im_id": "int"}
"""One image of the grounding file."""
GROUNDING_ANNOTATION: dict[str, str] = {"id": "int", "image_id": "int", "category_id": "int", "bbox": "nums:4",
                                        "area": "num", "role": "str", "segmentation": "dict"}
"""One annotation of the grounding file."""


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _problem(v: Any, kind: str) -> str | None:
    if kind == "int":
        return None if isinstance(v, int) and not isinstance(v, bool) else f"is {v!r}, not an integer"
    if kind == "num":
        return None if _is_num(v) else f"is {v!r}, not a finite number"
    if kind == "pos":
        return None if _is_num(v) and v > 0 else f"is {v!r}, not a positive number"
    if kind in ("str", "list", "dict"):
        t = {"str": str, "list": list, "dict": dict}[kind]
        return None if isinstance(v, t) else f"is a {type(v).__name__}, not a {kind}"
    base, n = kind.split(":")
    if not isinstance(v, list):
        return f"is a {type(v).__name__}, not a list of {n}"
    if len(v) != int(n):
        return f"has {len(v)} values, not {n}"
    ok = (lambda x: isinstance(x, int) and not isinstance(x, bool)) if base == "ints" else _is_num
    return None if all(ok(x) for x in v) else f"holds values that are not {'integers' if base == 'ints' else 'finite numbers'}"


def missing_fields(record: Any, rules: dict[str, str], file: str, where: str = "") -> list[str]:
    """Messages naming ``file``, ``where`` and each field of ``rules`` that ``record`` lacks or
    holds in the wrong kind; a record that is not a JSON object is one message."""
    at = f"{file} {where}".strip()
    if not isinstance(record, dict):
        return [f"{at}: is a {type(record).__name__}, not an object"]
    out = []
    for name, kind in rules.items():
        if name not in record:
            out.append(f"{at}: field {name} missing")
            continue
        why = _problem(record[name], kind)
        if why is not None:
            out.append(f"{at}: field {name} {why}")
    return out

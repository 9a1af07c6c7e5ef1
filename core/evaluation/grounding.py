"""Table I of a grounding stage on a ``cell datagen`` folder, through the stage contract."""

from __future__ import annotations

import time
from typing import Any

import structlog

log = structlog.get_logger(__name__)


def evaluate_grounding(stage: Any, data_dir: str, limit: int = 0, absent: bool = False, skip: int = 0,
                   use_depth: bool = True, network_only: bool = False) -> dict[str, Any]:
    """Table I of a set-up grounding ``stage`` on ``data_dir``, through the stage contract as a
    user meets it: every image is grounded with ``ground``, and a refusal (any
    :class:`GroundingError`) is a miss for AP and P@1; ``refused`` counts them. ``absent``:
    also ground each image's absent-referent caption (one phrase names a colour no visible block
    has) and report ``absent_refused``, the fraction answered with :class:`NothingGrounded`.
    ``skip``: leave out the first N images (e.g. those a threshold was calibrated on).
    ``use_depth``: give the stage the data's depth images (with their intrinsics) where present.
    ``network_only``: score the stage's network alone (:meth:`Grounder.ground_network`: RGB, the
    instruction as given, no checks, no refusals; the paper's setting) instead of ``ground``."""
    import numpy as np

    from cell.core.data import Camera, CameraIntrinsics, Observation
    from cell.core.datasets.examples import absent_variant, load_examples, read_depth_of, read_resized
    from cell.core.errors import GroundingError, NothingGrounded, ValidationError
    from cell.core.metrics import table_one

    exs = load_examples(data_dir, limit=limit + skip if limit else 0)[skip:]
    preds: list[Any] = []
    refused = 0
    absent_refused = 0
    with_depth = 0
    t0 = time.perf_counter()
    from tqdm import tqdm

    for ex in tqdm(exs, desc="eval grounding", unit="img", disable=len(exs) < 50):
        rgb = read_resized(ex.path, (ex.width, ex.height))
        K = np.asarray(ex.extra.get("K") or [[ex.width, 0, ex.width / 2], [0, ex.width, ex.height / 2], [0, 0, 1]])
        dk = read_depth_of(ex) if use_depth and not network_only else None
        depth = None
        if dk is not None:
            depth, K = dk
            with_depth += 1
        try:
            obs = Observation(rgb=rgb, camera=Camera(CameraIntrinsics.from_K(K, ex.width, ex.height), np.eye(4)),
                              depth=depth)
        except ValidationError as exc:  # e.g. no depth at all (closer than the sensor's range): a miss
            log.warning("image refused as input", image=str(ex.path), error=str(exc))
            refused += 1
            preds.append(None)
            continue
        if absent and not network_only:
            try:
                stage.ground(obs, absent_variant(ex)[1])
            except NothingGrounded:
                absent_refused += 1
            except GroundingError:
                pass
        try:
            g = stage.ground_network(obs, ex.caption) if network_only else stage.ground(obs, ex.caption)
            preds.append({"target": (g.target.box_xyxy, g.target.score), "base": (g.base.box_xyxy, g.base.score)})
        except GroundingError:
            refused += 1
            preds.append(None)
    m = table_one([e.boxes for e in exs], preds, [(e.width, e.height) for e in exs])
    m["refused"] = refused
    m["images_with_depth"] = with_depth
    m["network_only"] = network_only
    if absent:
        m["absent_refused"] = absent_refused / max(len(exs), 1)
    m["seconds_per_image"] = (time.perf_counter() - t0) / max(len(exs), 1)
    return m

"""Table I of a grounding stage on a ``cell datagen`` folder, through the stage contract, and the
pieces every grounding evaluation shares: the observation of an example, the outcome of one
``ground`` call, and whether a result names the right blocks."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import structlog

from cell.core.data import ROLES, Camera, CameraIntrinsics, GroundingResult, Observation
from cell.core.datasets.examples import GroundingExample, read_depth_of, read_resized

log = structlog.get_logger(__name__)

OutcomeKind = Literal["grounded", "ambiguous", "nothing", "other"]
"""How one ``ground`` call ended: a result, or a refusal by kind (:class:`AmbiguousReference`,
:class:`NothingGrounded`, any other :class:`GroundingError`)."""


def example_observation(ex: GroundingExample, use_depth: bool = True) -> Observation:
    """The observation a camera gives for ``ex``: its RGB image at the annotated size, the
    intrinsics of the data (a nominal pinhole where the folder has none), the camera at the
    origin of its own frame, and the depth image (m) where ``use_depth`` and the folder has one.
    Raises :class:`cell.core.errors.ValidationError` where the data cannot be an observation
    (e.g. a depth image without a single valid pixel)."""
    rgb = read_resized(ex.path, (ex.width, ex.height))
    K = np.asarray(ex.extra.get("K") or [[ex.width, 0, ex.width / 2], [0, ex.width, ex.height / 2], [0, 0, 1]],
                   dtype=float)
    dk = read_depth_of(ex) if use_depth else None
    depth = None
    if dk is not None:
        depth, K = dk
    return Observation(rgb=rgb, camera=Camera(CameraIntrinsics.from_K(K, ex.width, ex.height), np.eye(4)),
                       depth=depth)


@dataclass(frozen=True)
class Outcome:
    """One ``ground`` call: ``kind``, the result where grounded, the refusal's message otherwise."""

    kind: OutcomeKind
    result: GroundingResult | None = None
    message: str = ""

    @property
    def refused(self) -> bool:
        return self.result is None


def ground_outcome(stage: Any, obs: Observation, text: str) -> Outcome:
    """Ground ``text`` in ``obs`` with a set-up grounding stage; a refusal is an outcome, not an
    exception. Errors that are not a :class:`GroundingError` (a broken stage) propagate."""
    from cell.core.errors import AmbiguousReference, GroundingError, NothingGrounded

    try:
        return Outcome("grounded", stage.ground(obs, text))
    except AmbiguousReference as exc:
        return Outcome("ambiguous", message=str(exc))
    except NothingGrounded as exc:
        return Outcome("nothing", message=str(exc))
    except GroundingError as exc:
        return Outcome("other", message=str(exc))


def role_hits(result: GroundingResult | None, boxes: dict[str, Any], offset_xy: tuple[float, float] = (0.0, 0.0),
              min_iou: float = 0.5) -> dict[str, bool]:
    """Per role, whether ``result``'s box overlaps the true box (xyxy px) at IoU ≥ ``min_iou``;
    all False for a refusal. ``offset_xy``: added to the result's boxes first (a crop's origin
    in the image the true boxes are given in)."""
    from cell.core.data.grounding import box_iou

    if result is None:
        return {r: False for r in ROLES}
    shift = np.array([offset_xy[0], offset_xy[1], offset_xy[0], offset_xy[1]], float)
    return {r: box_iou(np.asarray(getattr(result, r).box_xyxy, float) + shift, np.asarray(boxes[r], float)) >= min_iou
            for r in ROLES}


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
    from tqdm import tqdm

    from cell.core.datasets.examples import absent_variant, load_examples
    from cell.core.errors import GroundingError, ValidationError
    from cell.core.metrics import table_one

    exs = load_examples(data_dir, limit=limit + skip if limit else 0)[skip:]
    preds: list[Any] = []
    refused = 0
    absent_refused = 0
    with_depth = 0
    t0 = time.perf_counter()
    for ex in tqdm(exs, desc="eval grounding", unit="img", disable=len(exs) < 50):
        try:
            obs = example_observation(ex, use_depth=use_depth and not network_only)
        except ValidationError as exc:  # e.g. no depth at all (closer than the sensor's range): a miss
            log.warning("image refused as input", image=str(ex.path), error=str(exc))
            refused += 1
            preds.append(None)
            continue
        with_depth += int(obs.depth is not None)
        if absent and not network_only:
            absent_refused += int(ground_outcome(stage, obs, absent_variant(ex)[1]).kind == "nothing")
        if network_only:
            try:
                g = stage.ground_network(obs, ex.caption)
            except GroundingError:
                g = None
        else:
            g = ground_outcome(stage, obs, ex.caption).result
        if g is None:
            refused += 1
            preds.append(None)
        else:
            preds.append({"target": (g.target.box_xyxy, g.target.score), "base": (g.base.box_xyxy, g.base.score)})
    m = table_one([e.boxes for e in exs], preds, [(e.width, e.height) for e in exs])
    m["refused"] = refused
    m["images_with_depth"] = with_depth
    m["network_only"] = network_only
    if absent:
        m["absent_refused"] = absent_refused / max(len(exs), 1)
    m["seconds_per_image"] = (time.perf_counter() - t0) / max(len(exs), 1)
    return m

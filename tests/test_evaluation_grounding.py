"""The grounding evaluation harness (`cell.core.evaluation.grounding`): the observation of an
example, the outcome of one `ground` call, role hits, and Table I through the contract, on the
toy dataset with a grounder that reads the rectangles' colours from the pixels."""

from __future__ import annotations

import re

import numpy as np
import pytest

from cell.core.data import GroundedPhrase, GroundingResult, Observation
from cell.core.datasets.examples import load_examples
from cell.core.errors import AmbiguousReference, NothingGrounded
from cell.core.evaluation.grounding import evaluate_grounding, example_observation, ground_outcome, role_hits
from cell.plugins.grounding.mdetr.toydata import COLOURS, write_toy_dataset

CAPTION = re.compile(r"put the (\w+) block on the (\w+) block")


class ColourGrounder:
    """Finds "the <colour> block" as the bounding box of the pixels of exactly that colour;
    refuses an unknown or absent colour (NothingGrounded) and "either" (AmbiguousReference).
    ``swap``: a defective variant that answers the roles the wrong way round."""

    def __init__(self, swap: bool = False) -> None:
        self.swap = swap

    def _find(self, rgb: np.ndarray, colour: str) -> np.ndarray:
        if colour not in COLOURS:
            raise NothingGrounded(f"no {colour} block in view")
        ys, xs = np.nonzero(np.all(rgb == np.array(COLOURS[colour], np.uint8), axis=2))
        if len(xs) == 0:
            raise NothingGrounded(f"no {colour} block in view")
        return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)

    def ground(self, obs: Observation, text: str) -> GroundingResult:
        if "either" in text:
            raise AmbiguousReference("which one?", role="target")
        m = CAPTION.search(text)
        if m is None:
            raise NothingGrounded("no block named")
        t, b = (self._find(obs.rgb, c) for c in m.groups())
        if self.swap:
            t, b = b, t
        return GroundingResult(GroundedPhrase(t, 1.0), GroundedPhrase(b, 1.0),
                               (obs.rgb.shape[1], obs.rgb.shape[0]), text)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy"), n=8, seed=3, size=(128, 96), split="val")


def test_example_observation_is_the_image_with_its_intrinsics(toy) -> None:
    ex = load_examples(str(toy))[0]
    obs = example_observation(ex)
    assert obs.rgb.shape == (ex.height, ex.width, 3) and obs.rgb.dtype == np.uint8
    assert obs.depth is None  # the toy set has no depth images
    np.testing.assert_allclose(obs.camera.intrinsics.K, np.asarray(ex.extra["K"], float))


def test_outcomes_name_the_refusal(toy) -> None:
    ex = load_examples(str(toy))[0]
    obs = example_observation(ex)
    g = ColourGrounder()
    out = ground_outcome(g, obs, ex.caption)
    assert out.kind == "grounded" and not out.refused
    assert all(role_hits(out.result, ex.boxes).values())
    nothing = ground_outcome(g, obs, "put the purple block on the red block")
    assert nothing.kind == "nothing" and nothing.refused and "purple" in nothing.message
    assert ground_outcome(g, obs, "put either block on the red block").kind == "ambiguous"
    assert role_hits(None, ex.boxes) == {"target": False, "base": False}


def test_role_hits_in_a_crop_shift_back_to_the_image() -> None:
    result = GroundingResult(GroundedPhrase(np.array([0.0, 0, 10, 10]), 1.0),
                             GroundedPhrase(np.array([20.0, 20, 30, 30]), 1.0), (40, 40))
    boxes = {"target": [5, 5, 15, 15], "base": [25, 25, 35, 35]}
    assert role_hits(result, boxes) == {"target": False, "base": False}
    assert role_hits(result, boxes, offset_xy=(5, 5)) == {"target": True, "base": True}


def test_table_one_through_ground_scores_a_reader_and_fails_a_swapper(toy) -> None:
    good = evaluate_grounding(ColourGrounder(), str(toy))
    assert good["n_images"] == 8 and good["refused"] == 0
    assert good["p_at_1_target"] == 1.0 and good["p_at_1_base"] == 1.0 and good["AP50"] > 0.99
    bad = evaluate_grounding(ColourGrounder(swap=True), str(toy))
    assert bad["p_at_1_target"] == 0.0 and bad["p_at_1_base"] == 0.0

"""The instruction decides the assembly: with the shipped LanPose weights and no action passed
in (LanPose's own action head picks the catalogue entry), replacing the action head's output by
random probabilities collapses the assembly figure while the object poses, which do not read the
instruction, stay exactly as they were."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cell.plugins.pose.lanpose.config import DEFAULT_WEIGHTS

pytestmark = pytest.mark.skipif(not Path(DEFAULT_WEIGHTS).exists(), reason="no shipped LanPose weights")


@pytest.fixture(scope="module")
def stage_and_data(tmp_path_factory):
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import generate_dataset
    from cell.plugins.pose.lanpose.config import LanPoseConfig
    from cell.plugins.pose.lanpose.estimator import LanPoseEstimator

    root = tmp_path_factory.mktemp("language_decides")
    generate_dataset(root, images=8, split="val", seed=77, config=DatagenConfig(shard_size=8), progress=False)
    stage = LanPoseEstimator(LanPoseConfig())
    stage.setup()
    yield stage, root
    stage.close()


def test_random_action_head_output_collapses_the_assembly(stage_and_data) -> None:
    import torch

    from cell.core.evaluation.pose import evaluate

    stage, root = stage_and_data
    trained = evaluate(root, stage, progress=False)
    network = stage._network
    rng = np.random.default_rng(0)

    def random_actions(obs, grounding, instruction):  # type: ignore[no-untyped-def]
        boxes, rois, K, p = network(obs, grounding, instruction)
        p = dict(p, action_prob=torch.from_numpy(rng.dirichlet(np.ones(7), size=1)).float())
        return boxes, rois, K, p

    stage._network = random_actions
    try:
        randomised = evaluate(root, stage, progress=False)
    finally:
        stage._network = network
    a_trained = trained["assembly"]["mean"]["add_0.1d"]
    a_random = randomised["assembly"]["mean"]["add_0.1d"]
    assert a_trained >= 70.0, trained["assembly"]
    assert a_trained - a_random >= 30.0, (a_trained, a_random)
    assert randomised["object"] == trained["object"]  # the object poses do not read the instruction

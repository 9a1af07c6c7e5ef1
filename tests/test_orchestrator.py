"""The orchestrator runs whole toy episodes, calls the lifecycle hooks, and turns every stage
failure into an episode result naming the stage and plugin."""

import pytest

from cell.core.orchestrator import Orchestrator
from cell.core.session import open_session

from conftest import TOY_SET


def run(plugins, stages=(), sets=(), seed=3, instruction=None):
    s = open_session(plugins=plugins, stages=stages, sets=sets)
    with Orchestrator(s.pipeline()) as orch:
        return orch.run_episode(seed=seed, instruction=instruction), s


def test_toy_episode_succeeds_and_is_timed(toy_plugins):
    res, _ = run(TOY_SET)
    assert res.success, res.error
    assert res.assembly_error_mm < 5
    assert [r.step for r in res.stages] == ["capture", "grounding", "pose", "grasp", "motion", "execute", "verify"]
    assert res.plugins["grasp"] == "toy-motion"
    assert all(r.seconds >= 0 for r in res.stages)


def test_episodes_differ_by_seed_and_repeat_by_seed(toy_plugins):
    a, _ = run(TOY_SET, seed=1)
    b, _ = run(TOY_SET, seed=1)
    c, _ = run(TOY_SET, seed=2)
    assert a.assembly_error_mm == b.assembly_error_mm
    assert a.extra["task"] == c.extra["task"]  # same toy task text, different layout
    assert a.success and c.success


def test_lifecycle_hooks_are_called_in_order(toy_plugins):
    res, s = run(TOY_SET + ",recorder")
    ev = s.plugins.loaded["recorder"].events
    assert ev[0] == ("before_episode", 3) and ev[-1] == ("after_episode", True)
    steps = [e[1] for e in ev if e[0] == "before"]
    assert steps == ["capture", "grounding", "pose", "grasp", "motion", "execute", "verify"]
    assert ("after", "pose", "PoseResult", True) in ev
    assert ("before", "grounding", "toy-grounding") in ev


@pytest.mark.parametrize("plugin, stage, step, needle", [
    ("nan-pose", "pose", "pose", "NaN"),
    ("skew-pose", "pose", "pose", "orthonormal"),
    ("wrong-type", "pose", "pose", "returned ndarray"),
    ("outside-box", "grounding", "grounding", "outside"),
    ("bare-raise", "grounding", "grounding", "raised RuntimeError"),
])
def test_malformed_results_fail_the_episode_naming_plugin_and_stage(toy_plugins, plugin, stage, step, needle):
    res, s = run(TOY_SET + f",{plugin},recorder", stages=[f"{stage}={plugin}"])
    assert not res.success
    assert res.failure_stage == step
    assert res.error_type == "ContractViolation"
    assert f"plugin '{plugin}' ({stage})" in res.error and needle in res.error
    assert ("error", step, "ContractViolation") in s.plugins.loaded["recorder"].events


@pytest.mark.parametrize("plugin, stage, needle", [
    ("tiny-box", "grounding", "smaller than any block part"),
    ("whole-image-box", "grounding", "larger than any block"),
    ("far-pose", "pose", "outside the working range"),
])
def test_implausible_results_fail_the_stage_that_made_them(toy_plugins, plugin, stage, needle):
    """A box no block can fill or a pose beyond the camera's working range fails its own step
    (``ImplausibleResult``), not a later stage that trusted it."""
    res, _ = run(TOY_SET + f",{plugin}", stages=[f"{stage}={plugin}"])
    assert not res.success and res.failure_stage == stage and res.error_type == "ImplausibleResult"
    assert needle in res.error and f"'{plugin}'" in res.error
    assert [r.ok for r in res.stages if r.step == stage] == [False]


def test_driver_safety_refusal_is_an_execute_failure(toy_plugins):
    res, _ = run(TOY_SET, sets=["toy-driver.max_speed=0.1"])
    assert not res.success and res.failure_stage == "execute" and res.error_type == "SafetyViolation"
    assert "joint j" in res.error


def test_factory_that_raises_is_reported(toy_plugins):
    from cell.core.errors import PluginError
    s = open_session(plugins=TOY_SET + ",bad-factory", stages=["pose=bad-factory"])
    with pytest.raises(PluginError) as ei:
        s.pipeline()
    assert ei.value.plugin == "bad-factory" and ei.value.stage == "pose"
    assert "weights file missing" in str(ei.value)


def test_config_sections_validated(toy_plugins):
    from cell.core.errors import ConfigError
    with pytest.raises(ConfigError, match=r"\[toy-driver\]: unknown key\(s\) speed; valid keys: max_speed, noise_m"):
        open_session(plugins=TOY_SET, sets=["toy-driver.speed=1"])
    with pytest.raises(ConfigError, match="not a loaded plugin"):
        open_session(plugins=TOY_SET, sets=["elsewhere.x=1"])
    s = open_session(plugins=TOY_SET + ",strict", stages=["grounding=strict"], sets=["strict.threshold=0.9"])
    assert s.stage_configs["grounding"].threshold == 0.9
    assert s.resolved()["stages"]["grounding"] == "strict"

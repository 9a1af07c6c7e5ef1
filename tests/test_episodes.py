"""Whole simulated episodes with the pinocchio grasp and motion stages (real PyBullet,
Pinocchio, pink and TOPP-RA), the eval command's files, and a bad plan that never moves."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cell.core.cli.eval_cmd import run_episodes, summarize, table_lines
from cell.core.data import PoseResult
from cell.core.orchestrator import Orchestrator, Pipeline
from cell.plugins.grounding.oracle import OracleGrounder
from cell.plugins.hardware.pybullet.driver import PyBulletDriver
from cell.plugins.hardware.pybullet.oracle import PyBulletOracle
from cell.plugins.motion.pinocchio.plugin import PinocchioGraspPlanner, PinocchioMotionPlanner
from cell.plugins.pose.oracle import OraclePose

PLUGINS = "oracle-grounding,oracle-pose,pybullet"
SUMMARY_KEYS = {"episodes", "success_rate", "grounding_rate", "per_block", "failures_by_stage", "survey", "per_action"}
ROW_KEYS = {"seed", "instruction", "target_type", "base_type", "action", "success", "assembly_error_mm",
            "failure_stage", "stages", "survey_view"}


def test_oracle_episodes_succeed(tmp_path: Path) -> None:
    rows = run_episodes(PLUGINS, 2, 3, progress=False, jsonl=tmp_path / "e.jsonl")
    assert [r["target_type"] for r in rows] == ["cube", "bar"]
    assert all(ROW_KEYS <= set(r) for r in rows)
    assert all(r["success"] for r in rows), [r["error"] for r in rows]
    assert all(r["assembly_error_mm"] < 5.0 for r in rows)
    assert len((tmp_path / "e.jsonl").read_text().splitlines()) == 2
    s = summarize(rows)
    assert set(s) == SUMMARY_KEYS and s["success_rate"] == 1.0
    assert set(s["per_block"]["cube"]) == {"trials", "success_rate", "grounding_rate"}
    assert s["survey"]["episodes_with_a_survey"] == 2 and all(r["survey_view"] == 0 for r in rows)
    assert "success (%)" in "\n".join(table_lines(s))
    assert sum(v["trials"] for v in s["per_action"].values()) == 2
    from cell.core.cli.eval_cmd import plot_summary
    assert plot_summary(s, tmp_path / "summary.png") and (tmp_path / "summary.png").stat().st_size > 10_000


def test_cli_run_single_episode_json() -> None:
    out = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "run", "--plugins", PLUGINS, "--seed", "5",
                          "--json"], capture_output=True, text=True, timeout=120)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["plugins"]["grasp"] == "pinocchio" and res["plugins"]["motion"] == "pinocchio"
    assert res["success"] is True and out.returncode == 0, res
    assert {"grasp", "motion", "execute", "verify"} <= set(res["stages"])


class _CollidingAssemblyPose(OraclePose):
    """True poses, except that the assembly pose is put inside the base block."""

    def estimate(self, observation, grounding, instruction):  # type: ignore[no-untyped-def]
        p = super().estimate(observation, grounding, instruction)
        return PoseResult(p.T_cam_target, p.T_cam_base, p.T_cam_base)


def test_infeasible_plan_fails_at_grasp_without_motion() -> None:
    driver = PyBulletDriver()
    stages = {"driver": driver, "grounding": OracleGrounder(), "pose": _CollidingAssemblyPose(),
              "grasp": PinocchioGraspPlanner(), "motion": PinocchioMotionPlanner()}
    names = {"driver": "pybullet", "grounding": "oracle-grounding", "pose": "bad-pose", "grasp": "pinocchio",
             "motion": "pinocchio"}
    pipe = Pipeline(stages=stages, plugin_names=names, oracle=PyBulletOracle(driver))
    orch = Orchestrator(pipe)
    try:
        orch.setup(seed=1)
        res = orch.run_episode(seed=1)
        q_look = driver.world.robot.joint_state().q
        assert res.failure_stage == "grasp" and res.error_type == "NoGraspFound"
        assert "assembly pose is in collision" in (res.error or "")
        assert [r.step for r in res.stages][-1] == "grasp"  # nothing after grasp ran: no motion
        assert np.allclose(driver.world.robot.commanded_q, q_look, atol=1e-9)
        assert np.linalg.norm(driver.world.robot.joint_state().qd) < 1e-6
    finally:
        orch.close()


@pytest.mark.parametrize("cmd", [["eval", "episodes", "--help"]])
def test_eval_cli_help(cmd: list[str]) -> None:
    out = subprocess.run([sys.executable, "-m", "cell.core.cli.main", *cmd], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "--episodes" in out.stdout


@pytest.mark.parametrize("seed", [40, 58])
def test_hard_release_and_tilted_grasp_seeds_succeed(seed: int) -> None:
    """40: release after a turned carry (stale pad contacts); 58: a cylinder whose only
    reachable grasps are tilted about the closing axis (A4 at its limit when straight down)."""
    from cell.core.blocks.vocabulary import BLOCK_TYPES
    from cell.core.session import open_session

    session = open_session(plugins=PLUGINS)
    orch = Orchestrator(session.pipeline())
    try:
        orch.setup(seed=seed)
        orch.p.oracle.target_type = BLOCK_TYPES[seed % len(BLOCK_TYPES)]  # type: ignore[union-attr]
        res = orch.run_episode(seed=seed)
    finally:
        orch.close()
    assert res.success, (res.failure_stage, res.error, res.assembly_error_mm)


def test_episodes_can_say_instructions_from_a_file(tmp_path: Path) -> None:
    from cell.core.cli.eval_cmd import read_instructions
    from cell.core.errors import UsageError

    f = tmp_path / "said.jsonl"
    f.write_text(json.dumps({"scene": 3, "instruction": "put the cube on top of the bar"}) + "\n"
                 + json.dumps({"scene": 4, "instruction": ""}) + "\n")
    assert read_instructions(f, 3, 2) == ["put the cube on top of the bar", ""]
    with pytest.raises(UsageError, match="scene 5"):
        read_instructions(f, 4, 2)
    (tmp_path / "bad.jsonl").write_text("{not json\n")
    with pytest.raises(UsageError, match="not JSON lines"):
        read_instructions(tmp_path / "bad.jsonl", 3, 1)
    # an empty instruction is never replaced by the scene's own: the episode fails at grounding
    rows = run_episodes(PLUGINS, 1, 4, progress=False, instructions=read_instructions(f, 4, 1))
    assert rows[0]["instruction"] == "" and rows[0]["failure_stage"] == "grounding"
    out = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "eval", "episodes", "--plugins", PLUGINS,
                          "--episodes", "1", "--seed", "9", "--instructions", str(f), "--out", str(tmp_path / "o"),
                          "--no-progress"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "scene 9" in out.stderr


def test_eval_episodes_json_and_summary_plot(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "eval", "episodes", "--plugins", PLUGINS,
                          "--episodes", "1", "--seed", "3", "--out", str(tmp_path / "o"), "--no-progress", "--json"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    assert set(s) == SUMMARY_KEYS and s["episodes"] == 1
    assert s == json.loads((tmp_path / "o" / "summary.json").read_text())
    assert (tmp_path / "o" / "summary.png").stat().st_size > 10_000

"""The conformance suites: first-party plugins pass them, and deliberately defective stages are
caught by the check meant for their defect."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from cell.core.testing import DriverConformance, GroundingConformance, PoseConformance
from cell.plugins.grounding.oracle import OracleGrounder
from cell.plugins.hardware.pybullet.driver import PyBulletDriver
from cell.plugins.pose.oracle import OraclePose

TOY = Path(__file__).parent / "toyplugins"


class TestOracleGroundingConformance(GroundingConformance):
    min_iou = 0.99

    @pytest.fixture
    def stage_factory(self):
        return OracleGrounder


class TestOraclePoseConformance(PoseConformance):
    max_add_s = 0.001
    min_pass_rate = 1.0

    @pytest.fixture
    def stage_factory(self):
        return OraclePose


class TestPyBulletDriverConformance(DriverConformance):
    @pytest.fixture
    def stage_factory(self):
        return PyBulletDriver


def _run_suite(tmp_path, body: str, *args: str) -> dict[str, str]:
    test = tmp_path / "test_defective.py"
    test.write_text(textwrap.dedent(body))
    report = tmp_path / "report.json"
    env = {"CELL_CONFORMANCE_REPORT": str(report), "PYTHONPATH": str(TOY)}
    import os
    env = {**os.environ, **env}
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(tmp_path),
                    "-c", os.devnull, str(test), *args], capture_output=True, text=True, env=env, timeout=600)
    return {r["check"]: r["status"] for r in json.loads(report.read_text())}


def test_suites_catch_defective_stages(tmp_path):
    out = _run_suite(tmp_path, '''
        import pytest
        from cell.core.testing import GroundingConformance, PoseConformance, MotionConformance
        from toy_cell import defective as d

        class TestOutside(GroundingConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.BoxOutsideImage

        class TestBare(GroundingConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.BareExceptionOnEmpty

        class TestRefuses(GroundingConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.AlwaysRefuses

        class TestRefusesDeclared(GroundingConformance):
            max_refusals = 3
            min_iou = 0.0
            @pytest.fixture
            def stage_factory(self):
                return d.AlwaysRefuses

        class TestNan(PoseConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.NanPose

        class TestSkew(PoseConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.SkewedRotation

        class TestLimits(MotionConformance):
            @pytest.fixture
            def grasp_factory(self):
                return d.TopDownGrasp

            @pytest.fixture
            def stage_factory(self):
                return d.PastJointLimits

        class TestExpected(GroundingConformance):
            expected_failures = {"check_empty_instruction_typed_error": "known: bare IndexError",
                                 "check_latency": "claimed slow, but it is fast"}
            @pytest.fixture
            def stage_factory(self):
                return d.BareExceptionOnEmpty
        ''')
    # keyed by check name; several classes share names, so look per class via the ids in the report
    report = json.loads((tmp_path / "report.json").read_text())
    by = {(r["suite"], r["check"]): r["status"] for r in report}
    assert by[("TestOutside", "check_valid_result_on_scenes")] == "fail"
    assert by[("TestBare", "check_empty_instruction_typed_error")] == "fail"
    assert by[("TestBare", "check_valid_result_on_scenes")] == "pass"
    assert by[("TestRefuses", "check_valid_result_on_scenes")] == "fail"
    assert by[("TestRefuses", "check_accuracy")] == "fail"
    assert by[("TestRefusesDeclared", "check_valid_result_on_scenes")] == "fail"  # declaring leniency does not help
    assert by[("TestNan", "check_valid_result_on_scenes")] == "fail"
    assert by[("TestSkew", "check_valid_result_on_scenes")] == "fail"
    assert by[("TestLimits", "check_plans_respect_limits")] == "fail"
    assert by[("TestExpected", "check_empty_instruction_typed_error")] == "xfail"
    assert by[("TestExpected", "check_latency")] == "xpass-strict"  # a fixed failure shows up
    assert out


def test_cli_conformance_table():
    r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "plugins", "check", "oracle-pose", "--conformance"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "check_accuracy" in r.stdout and "PASS" in r.stdout and "0 failed" in r.stdout


METAMORPHIC_RUNS = {
    "TestBlind": "follow or roles or empty_instruction or accuracy or absent",
    "TestSwapper": "follow or accuracy",
    "TestWording": "other_words",
    "TestBoxBlind": "roles or accuracy",
    "TestJitter": "jitter",
    "TestConfident": "empty_table",
    "TestBelow": "clear_of_the_support",
    "TestFixedGrasp": "turns_with",
    "TestSlow": "uses_the_speed",
}
"""Per defective stage, the checks it is run through (pytest -k): those the tests below read."""


@pytest.fixture(scope="module")
def metamorphic(tmp_path_factory) -> dict:
    """One suite run over the defective stages of the metamorphic checks: (suite, check) → its
    report record (status, message, properties)."""
    tmp_path = tmp_path_factory.mktemp("metamorphic")
    _run_suite(tmp_path, '''
        import pytest
        from cell.core.testing import GraspConformance, GroundingConformance, MotionConformance, PoseConformance
        from toy_cell import defective as d

        class TestBlind(GroundingConformance):
            min_iou = 0.0  # declared: ignored, the suite's bar stays
            @pytest.fixture
            def stage_factory(self):
                return d.LanguageBlind

        class TestSwapper(GroundingConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.RoleSwapper

        class TestWording(GroundingConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.WordingBrittle

        class TestBoxBlind(PoseConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.BoxIgnoringPose

        class TestJitter(PoseConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.JitterSensitivePose

        class TestConfident(PoseConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.ConfidentOnEmptyTable

        class TestBelow(GraspConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.BelowTheSupport

        class TestFixedGrasp(GraspConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.TopDownGrasp

        class TestSlow(MotionConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.SlowPlanner
        ''', "-k", " or ".join(f"({suite} and ({checks}))" for suite, checks in METAMORPHIC_RUNS.items()))
    return {(r["suite"], r["check"]): r for r in json.loads((tmp_path / "report.json").read_text())}


def test_accuracy_is_shown_beside_the_oracle_and_the_shipped_plugin(metamorphic) -> None:
    """The accuracy figure of a defective stage comes with the oracle's and the shipped plugin's
    on the same scenes."""
    blind = metamorphic[("TestBlind", "check_accuracy")]["properties"]
    assert blind["mean_iou"] < 0.5 and blind["reference_oracle_grounding"] == 1.0
    assert blind["reference_mdetr"] >= 0.9
    pose = metamorphic[("TestBoxBlind", "check_accuracy")]["properties"]
    assert pose["reference_oracle_pose"] == 1.0 and pose["reference_lanpose"] >= 0.8


def test_metamorphic_checks_catch_stages_that_ignore_their_inputs(metamorphic) -> None:
    """A grounder blind to the words, one that exchanges the roles, and a pose estimator blind
    to the boxes pass the contract checks; the metamorphic checks reject each of them, while the
    shipped grounder and estimator pass the same checks (in their own suites)."""
    by = {k: r["status"] for k, r in metamorphic.items()}
    assert by[("TestBlind", "check_roles_follow_the_words")] == "fail"
    assert by[("TestBlind", "check_target_follows_a_new_referent")] == "fail"
    assert by[("TestBlind", "check_empty_instruction_typed_error")] == "fail"
    assert by[("TestBlind", "check_accuracy")] == "fail"
    assert by[("TestSwapper", "check_target_follows_a_new_referent")] == "fail"
    assert by[("TestSwapper", "check_accuracy")] == "fail"
    assert by[("TestBoxBlind", "check_roles_follow_the_boxes")] == "fail"
    assert by[("TestBoxBlind", "check_accuracy")] == "fail"
    # the shipped grounder and estimator pass these checks in tests/test_mdetr_conformance.py and
    # tests/test_first_party_conformance.py


def test_the_other_metamorphic_checks_have_teeth(metamorphic) -> None:
    """Each remaining metamorphic check rejects the defect it is meant for: a grounder whose roles
    change with the wording, one blind to the words (for the absent referent), a pose that jumps
    with a pixel of box, one confident on empty table, a grasp through the support, one that
    ignores how the scene is turned, and a planner that crawls inside the limits. The shipped
    plugins pass the same checks (tests/test_mdetr_conformance.py,
    tests/test_first_party_conformance.py)."""
    by = {k: r["status"] for k, r in metamorphic.items()}
    assert by[("TestWording", "check_same_task_other_words")] == "fail"
    assert by[("TestBlind", "check_absent_referent_refused")] == "fail"
    assert by[("TestJitter", "check_box_jitter_bounded")] == "fail"
    assert by[("TestConfident", "check_empty_table_box_refused_or_flagged")] == "fail"
    assert by[("TestBelow", "check_grasp_clear_of_the_support")] == "fail"
    assert by[("TestFixedGrasp", "check_grasp_turns_with_the_scene")] == "fail"
    assert by[("TestSlow", "check_uses_the_speed_the_limits_allow")] == "fail"


def test_grasp_and_driver_suites_catch_their_defects(tmp_path):
    """A grasp wider than the stroke and a driver streaming without its guard are each caught;
    the shipped pinocchio grasp passes the new grasp checks."""
    _run_suite(tmp_path, '''
        import pytest
        from cell.core.testing import DriverConformance, GraspConformance
        from toy_cell import defective as d

        class TestWide(GraspConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.WideGrasp

        class TestUnguarded(DriverConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.UnguardedDriver
        ''', "-k", "valid_grasps or limit_violation")
    by = {(r["suite"], r["check"]): r["status"] for r in json.loads((tmp_path / "report.json").read_text())}
    assert by[("TestWide", "check_valid_grasps_on_scenes")] == "fail"
    assert by[("TestUnguarded", "check_refuses_limit_violation_without_moving")] == "fail"
    # the shipped pinocchio grasp passes these checks in tests/test_first_party_conformance.py


def test_view_and_clearance_checks_catch_their_defects(tmp_path):
    """A pose estimator whose error is fixed in the camera frame (3 cm along its x and y axes)
    and a planner whose plan dives 8 cm below the grasp, through the support plane, are each
    rejected by the check meant for them; the dive passes the safety guard, so only the
    clearance check sees it, and the truth agrees with itself across the two views. The shipped
    lanpose estimator and pinocchio planner pass the same checks in
    tests/test_first_party_conformance.py."""
    _run_suite(tmp_path, '''
        import pytest
        from cell.core.testing import MotionConformance, PoseConformance
        from cell.plugins.pose.oracle import OraclePose
        from toy_cell import defective as d

        class TestTruthAcrossViews(PoseConformance):
            @pytest.fixture
            def stage_factory(self):
                return OraclePose

        class TestViewDependent(PoseConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.CameraFrameOffsetPose

        class TestDive(MotionConformance):
            @pytest.fixture
            def stage_factory(self):
                return d.DivesThroughTable
        ''', "-k", "agrees_across_views or stay_clear or respect_limits")
    report = {(r["suite"], r["check"]): r for r in json.loads((tmp_path / "report.json").read_text())}
    truth = report[("TestTruthAcrossViews", "check_world_pose_agrees_across_views")]
    agreed, compared = (int(v) for v in truth["properties"]["views_agree"].split("/"))
    assert truth["status"] == "pass" and agreed == compared >= 2
    assert truth["properties"]["view_disagreement_mm"] < 1.0
    shifted = report[("TestViewDependent", "check_world_pose_agrees_across_views")]
    assert shifted["status"] == "fail" and shifted["properties"]["views_agree"] == f"0/{compared}"
    assert shifted["properties"]["view_disagreement_mm"] > 25.0  # 2·sin(22.5°)·42 mm ≈ 32 mm
    assert report[("TestDive", "check_plans_respect_limits")]["status"] == "pass"
    dive = report[("TestDive", "check_plans_stay_clear_of_plane_and_base")]
    assert dive["status"] == "fail" and "dive at t =" in dive["message"]
    assert dive["properties"]["gripper_above_plane_mm"] < -50.0

"""The ``cell`` command line, run as a subprocess like a user would."""

import json
import shutil
import subprocess
import sys

import pytest

from conftest import TOY_SET

CELL = [sys.executable, "-m", "cell.core.cli.main"]


def cell(*args, env=None, cwd=None):
    return subprocess.run(CELL + list(args), capture_output=True, text=True, timeout=120, env=env, cwd=cwd)


def test_console_script_installed():
    exe = shutil.which("cell")
    assert exe, "the `cell` console script is not on PATH"
    out = subprocess.run([exe, "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("cell ")


@pytest.mark.parametrize("verb", [[], ["plugins"], ["plugins", "list"], ["plugins", "check"], ["run"]])
def test_help_on_every_verb(verb):
    r = cell(*verb, "--help")
    assert r.returncode == 0 and "usage: cell" in r.stdout


def test_plugins_list_json(toy_plugins):
    r = cell("plugins", "list", "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    by = {d["name"]: d for d in rows}
    assert set(rows[0]) >= {"name", "stages", "distribution", "version"}
    assert by["toy-motion"]["stages"] == ["grasp", "motion"]
    assert by["broken-import"]["distribution"] == "cell-toy-plugins"  # listed without importing


def test_plugins_list_verbose_reports_broken_plugins(toy_plugins):
    r = cell("plugins", "list", "--verbose")
    assert r.returncode == 0, r.stderr
    line = next(line for line in r.stdout.splitlines() if line.startswith("broken-import"))
    assert "failed to import" in line


def test_plugins_check(toy_plugins):
    ok = cell("plugins", "check", "toy-motion")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "satisfies MotionPlanner" in ok.stdout
    bad = cell("plugins", "check", "broken-import")
    assert bad.returncode == 1 and "failed to import" in bad.stdout
    bad = cell("plugins", "check", "bad-hook")
    assert bad.returncode == 1 and "invalid hook implementations" in bad.stdout
    bad = cell("plugins", "check", "bad-factory")
    assert bad.returncode == 1 and "weights file missing" in bad.stdout


def test_run_json_success(toy_plugins, tmp_path):
    r = cell("run", "--plugins", TOY_SET, "--seed", "4", "--json", "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    for k in ("success", "failure_stage", "error", "assembly_error_mm", "rotation_error_deg", "instruction",
              "plugins", "stages"):
        assert k in res
    assert res["success"] is True and res["failure_stage"] is None
    assert res["stages"]["pose"]["plugin"] == "toy-pose" and res["stages"]["pose"]["seconds"] >= 0
    assert res["plugins"]["motion"] == "toy-motion"
    cfg = json.loads((tmp_path / "o" / "config.json").read_text())
    assert cfg["stages"]["driver"] == "toy-driver"
    assert json.loads((tmp_path / "o" / "result.json").read_text())["success"] is True


def test_run_human_summary_and_failed_episode_exit_1(toy_plugins):
    r = cell("run", "--plugins", TOY_SET + ",nan-pose", "--stage", "pose=nan-pose")
    assert r.returncode == 1
    assert "FAILED at pose" in r.stdout and "plugin 'nan-pose' (pose)" in r.stdout


def test_cell_plugins_env(toy_plugins, monkeypatch):
    import os
    env = dict(os.environ, CELL_PLUGINS=TOY_SET)
    r = cell("run", "--json", env=env)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["plugins"]["driver"] == "toy-driver"


def test_config_file_plugins_and_sections(toy_plugins, tmp_path):
    (tmp_path / "cell.toml").write_text(f'plugins = {json.dumps(TOY_SET.split(","))}\n[toy-driver]\nmax_speed = 0.1\n')
    r = cell("run", "--json", cwd=tmp_path)
    assert r.returncode == 1 and json.loads(r.stdout)["failure_stage"] == "execute"
    r = cell("run", "--json", "--set", "toy-driver.max_speed=2.0", cwd=tmp_path)
    assert r.returncode == 0, r.stdout


@pytest.mark.parametrize("args, needle", [
    (["run", "--plugins", "nope"], "unknown plugin 'nope'; installed plugins:"),
    (["run", "--plugins", TOY_SET, "--set", "oops"], "malformed --set"),
    (["run", "--plugins", TOY_SET, "--set", "toy-driver.speed=3"], "unknown key(s) speed"),
    (["run", "--plugins", TOY_SET, "--stage", "dance=x"], "unknown stage"),
    (["run", "--plugins", "broken-import"], "failed to import"),
    (["run", "--plugins", "toy-driver,toy-pose,nan-pose"], "several named plugins provide it (nan-pose, toy-pose)"),
])
def test_usage_errors_exit_2(toy_plugins, args, needle):
    r = cell(*args)
    assert r.returncode == 2, r.stdout + r.stderr
    assert needle in r.stderr
    assert "Traceback" not in r.stderr


def test_unknown_plugin_lists_the_known_ones(toy_plugins):
    r = cell("run", "--plugins", "nope")
    assert "toy-driver" in r.stderr


def test_log_json_lines_go_to_stderr(toy_plugins):
    r = cell("--log-json", "--log-level", "info", "run", "--plugins", TOY_SET, "--json")
    assert r.returncode == 0
    json.loads(r.stdout)
    events = [json.loads(line) for line in r.stderr.splitlines() if line.strip()]
    assert any(e.get("event") == "step done" and e.get("step") == "pose" for e in events)


def test_factory_that_raises_is_an_episode_failure_naming_plugin_and_stage(toy_plugins):
    r = cell("run", "--plugins", TOY_SET + ",bad-factory", "--stage", "pose=bad-factory", "--json")
    assert r.returncode == 1, r.stderr
    res = json.loads(r.stdout)
    assert res["failure_stage"] == "pose" and res["error_type"] == "PluginError"
    assert "bad-factory" in res["error"] and "weights file missing" in res["error"]


def test_plugin_verbs_work_without_naming_the_plugin() -> None:
    """A verb an installed plugin declares (``cell.commands`` entry points) is listed in
    ``cell --help`` and loads its plugin on use: no ``--plugins iiwa`` needed."""
    import subprocess
    import sys

    top = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "--help"], capture_output=True, text=True,
                         timeout=120)
    assert top.returncode == 0 and "emulate" in top.stdout and "iiwa" in top.stdout
    for argv in (["emulate", "sunrise", "--help"], ["iiwa", "status", "--help"]):
        r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", *argv], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0 and "usage: cell " + " ".join(argv[:2]) in r.stdout, r.stdout + r.stderr

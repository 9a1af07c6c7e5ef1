"""`cell eval episodes` output folders: a finished run is never overwritten, an interrupted one
resumes where it stopped, --force moves the old run aside, the summary always matches the rows,
Ctrl-C ends cleanly, and --workers runs local processes that give the same rows."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cell.core.cli.run_folder import RunFolder, read_rows
from cell.core.errors import UsageError

PLUGINS = "oracle-grounding,oracle-pose,pybullet"


def _eval(out: Path, *extra: str, episodes: int = 2, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cell.core.cli.main", "eval", "episodes", "--plugins", PLUGINS,
                           "--episodes", str(episodes), "--seed", "3", "--out", str(out), "--no-progress", *extra],
                          capture_output=True, text=True, timeout=timeout)


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("ev") / "run"
    r = _eval(out)
    assert r.returncode == 0, r.stderr
    return out


def test_a_finished_run_is_refused_and_kept(finished: Path) -> None:
    before = (finished / "episodes.jsonl").read_text()
    r = _eval(finished)
    assert r.returncode == 2 and "--resume" in r.stderr and "Traceback" not in r.stderr
    assert (finished / "episodes.jsonl").read_text() == before
    rows = read_rows(finished / "episodes.jsonl")
    assert [x["seed"] for x in rows] == [3, 4] and _summary(finished)["episodes"] == 2


def test_an_interrupted_run_resumes_where_it_stopped(finished: Path, tmp_path: Path) -> None:
    out = tmp_path / "cut"
    out.mkdir()
    for name in ("run.json", "summary.json"):
        (out / name).write_text((finished / name).read_text())
    first = (finished / "episodes.jsonl").read_text().splitlines()[0]
    (out / "episodes.jsonl").write_text(first + "\n" + '{"seed": 4, "succ')  # killed while writing row 2
    r = _eval(out, "--resume")
    assert r.returncode == 0, r.stderr
    assert "1 of 2 episodes already" in r.stdout
    rows = read_rows(out / "episodes.jsonl")
    assert [x["seed"] for x in rows] == [3, 4]
    assert rows[0] == json.loads(first)                                   # the finished episode was kept
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 2    # the cut line is gone
    assert _summary(out) == _summary(finished)
    r = _eval(out, "--resume", episodes=3)
    assert r.returncode == 2 and "other settings (episodes)" in r.stderr


def test_force_moves_the_old_run_aside(finished: Path, tmp_path: Path) -> None:
    folder = RunFolder(tmp_path / "f", {"a": 1})
    folder.add({"seed": 1, "success": True})
    folder.finish()
    again = RunFolder(tmp_path / "f", {"a": 2}, force=True)
    assert again.moved_to is not None and read_rows(again.moved_to / "episodes.jsonl") == [{"seed": 1, "success": True}]
    assert read_rows(tmp_path / "f" / "episodes.jsonl") == []
    with pytest.raises(UsageError, match="exclude"):
        RunFolder(tmp_path / "g", {}, resume=True, force=True)
    with pytest.raises(UsageError, match="no run to continue"):
        RunFolder(tmp_path / "h", {}, resume=True)


def test_an_out_that_is_a_file_is_refused_before_anything_runs(tmp_path: Path) -> None:
    f = tmp_path / "taken"
    f.write_text("mine")
    t0 = time.perf_counter()
    r = _eval(f)
    assert r.returncode == 2 and "is a file" in r.stderr and f.read_text() == "mine"
    assert time.perf_counter() - t0 < 60


def test_ctrl_c_stops_cleanly_with_a_consistent_folder(tmp_path: Path) -> None:
    out = tmp_path / "int"
    p = subprocess.Popen([sys.executable, "-m", "cell.core.cli.main", "eval", "episodes", "--plugins", PLUGINS,
                          "--episodes", "40", "--seed", "3", "--out", str(out), "--no-progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         # an ignored SIGINT is inherited across exec (a test before may leave it ignored
                         # in this process); a user's shell gives the command the default disposition
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and len(read_rows(out / "episodes.jsonl")) < 1:
        time.sleep(0.2)
    os.kill(p.pid, signal.SIGINT)
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 130 and "Traceback" not in stderr and "--resume" in stderr
    rows = read_rows(out / "episodes.jsonl")
    assert 1 <= len(rows) < 40 and _summary(out)["episodes"] == len(rows)


def test_local_workers_give_the_rows_of_one_process(finished: Path, tmp_path: Path) -> None:
    out = tmp_path / "par"
    r = _eval(out, "--workers", "2")
    assert r.returncode == 0, r.stderr
    one, two = read_rows(finished / "episodes.jsonl"), read_rows(out / "episodes.jsonl")
    strip = ("stages", "wall_s")
    assert [{k: v for k, v in x.items() if k not in strip} for x in two] == \
        [{k: v for k, v in x.items() if k not in strip} for x in one]


def test_workers_share_the_cores_out() -> None:
    """Each of N local workers runs torch on cores // N threads (at least one), the OpenMP and MKL
    variables saying the same; torch's default would give every worker all cores."""
    import os
    import subprocess
    import sys

    cores = os.cpu_count() or 1
    counts = (1, 2, cores + 3)
    code = ("import os, torch; from cell.core.cli.eval_cmd import share_cores\n"
            f"for w in {counts!r}:\n"
            "    n = share_cores(w)\n"
            "    print(n, torch.get_num_threads(), os.environ['OMP_NUM_THREADS'], os.environ['MKL_NUM_THREADS'])")
    lines = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.splitlines()
    assert len(lines) == len(counts)
    for workers, line in zip(counts, lines):
        want = str(max(cores // workers, 1))
        assert line.split() == [want] * 4, (workers, line)

"""Robustness cases a user meets, checked through the real components (no mocks): corrupt weights
in every evaluation, ``--workers`` without Ray, Ctrl-C during ``cell datagen``, ``datagen check``
naming the file and the field of a structural problem, the pose stage handed boxes no block
fills, and a half-size image with consistent intrinsics.

Each test is one case as a user triggers it; they are sized for a 2-core machine (one small
dataset shared by the module, one or two episodes per subprocess)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).parents[1]
MDETR_WEIGHTS = ROOT / "plugins" / "grounding" / "mdetr" / "weights" / "mdetr_tiny.safetensors"
LANPOSE_WEIGHTS = ROOT / "plugins" / "pose" / "lanpose" / "weights" / "lanpose.safetensors"
DATAGEN = ["--images", "6", "--shard-size", "2", "--split", "val", "--seed", "77", "--no-progress"]


def _cli(*argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cell.core.cli.main", *argv], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    """Six val images in three shards, written by an uninterrupted ``cell datagen``."""
    d = tmp_path_factory.mktemp("rows") / "data"
    r = _cli("datagen", "--out", str(d), *DATAGEN, timeout=600)
    assert r.returncode == 0, r.stderr
    return d


def _flip_a_bit(src: Path, dst: Path) -> Path:
    data = bytearray(src.read_bytes())
    header = int.from_bytes(data[:8], "little")
    data[8 + header + (len(data) - 8 - header) // 2] ^= 0x10
    dst.write_bytes(bytes(data))
    return dst


# --- weights with a flipped bit: every evaluation exits non-zero naming the file -------------

@pytest.mark.parametrize("verb", ["episodes", "pose", "grounding"])
def test_every_evaluation_refuses_bit_flipped_weights_naming_the_file(verb: str, dataset: Path, tmp_path: Path) -> None:
    if verb == "episodes":
        bad = _flip_a_bit(MDETR_WEIGHTS, tmp_path / "flipped_mdetr.safetensors")
        argv = ["eval", "episodes", "--plugins", "mdetr,oracle-pose,pybullet", "--episodes", "1", "--seed", "0",
                "--out", str(tmp_path / "ev"), "--no-progress", "--set", f"mdetr.weights={bad}"]
    elif verb == "pose":
        bad = _flip_a_bit(LANPOSE_WEIGHTS, tmp_path / "flipped_lanpose.safetensors")
        argv = ["eval", "pose", "--plugins", "lanpose", "--data", str(dataset), "--weights", str(bad), "--no-progress"]
    else:
        bad = _flip_a_bit(MDETR_WEIGHTS, tmp_path / "flipped_mdetr.safetensors")
        argv = ["eval", "grounding", "--plugins", "mdetr", "--data", str(dataset), "--set", f"mdetr.weights={bad}"]
    r = _cli(*argv)
    assert r.returncode != 0, (verb, r.stdout[-500:])
    assert "Traceback" not in r.stderr, (verb, r.stderr[-2000:])
    # the message must say which file is damaged, not an unrelated follow-on error
    assert bad.name in r.stderr and "corrupt" in r.stderr, (verb, r.stderr[-1000:])


# --- --workers 2 without --executor ray -------------------------------------------------------

def _children(pid: int) -> list[bytes]:
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(Path(f"/proc/{d}/cmdline").read_bytes())
        except (OSError, ValueError, IndexError):
            continue
    return out


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads child processes from /proc")
def test_local_workers_really_run_side_by_side(tmp_path: Path) -> None:
    """``--workers 2`` starts two worker processes (a silently ignored flag would give the same
    rows from one process, which is all the row-equality test can see); stopped once seen."""
    out = tmp_path / "w2"
    p = subprocess.Popen([sys.executable, "-m", "cell.core.cli.main", "eval", "episodes", "--plugins",
                          "oracle-grounding,oracle-pose,pybullet", "--episodes", "4", "--seed", "3", "--out", str(out),
                          "--no-progress", "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    most, deadline = 0, time.monotonic() + 120
    try:
        while p.poll() is None and most < 2 and time.monotonic() < deadline:
            most = max(most, sum(b"spawn_main" in c for c in _children(p.pid)))
            time.sleep(0.1)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
        _, stderr = p.communicate(timeout=60)
    assert most == 2, f"{most} worker processes seen (exit {p.returncode}): {stderr[-1000:]}"


# --- Ctrl-C during cell datagen ---------------------------------------------------------------

def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_datagen_ctrl_c_is_clean_check_counts_and_a_rerun_is_byte_identical(dataset: Path, tmp_path: Path,
                                                                              capsys) -> None:  # type: ignore[no-untyped-def]
    from cell.core.cli.main import main

    out = tmp_path / "cut"
    p = subprocess.Popen([sys.executable, "-m", "cell.core.cli.main", "datagen", "--out", str(out), *DATAGEN],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out / "val" / "000000" / "scene_gt.json").exists():
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGINT)
    _, stderr = p.communicate(timeout=120)
    assert p.returncode == 130, stderr[-2000:]
    assert "Traceback" not in stderr and "interrupted" in stderr, stderr[-2000:]
    shards = [s for s in (out / "val").iterdir() if s.name.isdigit()]
    assert 1 <= len(shards) < 3, "the interrupt came too late to test anything"
    assert main(["datagen", "check", str(out)]) == 1
    assert f"incomplete ({2 * len(shards)} of 6 images on disk)" in capsys.readouterr().out
    r = _cli("datagen", "--out", str(out), *DATAGEN, timeout=600)
    assert r.returncode == 0, r.stderr
    assert _tree(out) == _tree(dataset)  # the resumed dataset is the uninterrupted one, byte for byte


def test_sigterm_stops_datagen_workers_too(tmp_path: Path) -> None:
    """``kill`` (SIGTERM) on ``cell datagen --workers 2`` takes the command's interrupt path: exit
    143 with one line, and no worker of its process group is left rendering."""
    out = tmp_path / "term"
    p = subprocess.Popen([sys.executable, "-m", "cell.core.cli.main", "datagen", "--out", str(out), *DATAGEN,
                          "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(out.glob("val/.tmp-*")):
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGTERM)
    _, stderr = p.communicate(timeout=60)
    assert p.returncode == 143, stderr[-2000:]
    assert "Traceback" not in stderr and "terminated" in stderr, stderr[-2000:]
    deadline = time.monotonic() + 10
    alive = True
    while alive and time.monotonic() < deadline:
        try:
            os.killpg(p.pid, 0)
            time.sleep(0.1)
        except ProcessLookupError:
            alive = False
    assert not alive, "a datagen worker outlived the command"


# --- datagen check names the file and the field of a structural problem -----------------------

def _edit(path: Path, fn) -> None:  # type: ignore[no-untyped-def]
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def _short_rotation(d: Path) -> None:
    _edit(d / "val" / "000001" / "scene_gt.json", lambda j: j["1"][0].update(cam_R_m2c=j["1"][0]["cam_R_m2c"][:5]))


def _no_obj_id(d: Path) -> None:
    _edit(d / "val" / "000001" / "scene_gt.json", lambda j: j["1"][0].pop("obj_id"))


def _no_bbox(d: Path) -> None:
    _edit(d / "grounding_val.json", lambda j: j["annotations"][0].pop("bbox"))


def _no_depth_scale(d: Path) -> None:
    _edit(d / "val" / "000001" / "scene_camera.json", lambda j: j["1"].pop("depth_scale"))


def _no_scene_grounding(d: Path) -> None:
    (d / "val" / "000001" / "scene_grounding.json").unlink()


@pytest.mark.parametrize("edit, file, field", [
    (_short_rotation, "scene_gt.json", "cam_R_m2c"),
    (_no_obj_id, "scene_gt.json", "obj_id"),
    (_no_bbox, "grounding_val.json", "bbox"),
    (_no_depth_scale, "scene_camera.json", "depth_scale"),       # `cell eval pose` raises KeyError on it
    (_no_scene_grounding, "scene_grounding.json", "scene_grounding"),  # `cell eval pose` raises FileNotFoundError
])
def test_check_names_the_file_and_the_field(dataset: Path, tmp_path: Path, capsys, edit, file: str,
                                            field: str) -> None:  # type: ignore[no-untyped-def]
    from cell.core.cli.main import main

    d = tmp_path / "data"
    shutil.copytree(dataset, d)
    edit(d)
    assert main(["datagen", "check", str(d)]) == 1
    out = capsys.readouterr().out
    assert "Traceback" not in out
    assert any(file in line and field in line for line in out.splitlines()), out


# --- the pose stage handed boxes no block fills, and a half-size image ---------------------------

@pytest.fixture(scope="module")
def lanpose():  # type: ignore[no-untyped-def]
    from cell.plugins.pose.lanpose.config import LanPoseConfig
    from cell.plugins.pose.lanpose.estimator import LanPoseEstimator

    est = LanPoseEstimator(LanPoseConfig(threads=1))
    est.setup()
    yield est
    est.close()


@pytest.fixture(scope="module")
def views(dataset: Path):  # type: ignore[no-untyped-def]
    """(rgb, metric depth, record, target box, base box, an empty-table box) of every image with
    a target and a base."""
    import cv2
    from cell.core.datasets.records import read_records

    out = []
    for rec in read_records(dataset):
        roles = {d["role"]: d for d in rec.instances}
        if not {"target", "base"} <= set(roles):
            continue
        rgb = cv2.cvtColor(cv2.imread(str(rec.rgb_path)), cv2.COLOR_BGR2RGB)
        depth = cv2.imread(str(rec.depth_path), cv2.IMREAD_UNCHANGED).astype(np.float32) * np.float32(
            getattr(rec, "_depth_scale") / 1000.0)
        occupied = np.zeros((rec.height, rec.width), bool)
        for inst in rec.instances:
            x1, y1, x2, y2 = inst["box_xyxy"].astype(int)
            occupied[max(y1 - 15, 0):y2 + 15, max(x1 - 15, 0):x2 + 15] = True
        tb = roles["target"]["box_xyxy"]
        c = (tb[:2] + tb[2:]) / 2
        free = [(np.hypot(x + 30 - c[0], y + 30 - c[1]), x, y) for y in range(0, rec.height - 60, 10)
                for x in range(0, rec.width - 60, 10) if not occupied[y:y + 60, x:x + 60].any()
                and np.all(depth[y:y + 60, x:x + 60] > 0)]
        if free:
            _, x, y = min(free)
            out.append((rgb, depth, rec, tb, roles["base"]["box_xyxy"], np.array([x, y, x + 60, y + 60], float)))
    assert len(out) >= 3, "too few usable images"
    return out


def _observe(rgb, depth, rec, K=None):  # type: ignore[no-untyped-def]
    from cell.core.data import Camera, CameraIntrinsics, Observation

    K = rec.K if K is None else K
    h, w = rgb.shape[:2]
    return Observation(rgb=rgb, camera=Camera(CameraIntrinsics.from_K(K, w, h), rec.T_world_cam), depth=depth)


def _estimate(est, obs, rec, target_box, base_box):  # type: ignore[no-untyped-def]
    from cell.core.data import GroundedPhrase, GroundingResult

    g = GroundingResult(GroundedPhrase(np.asarray(target_box, float), 1.0), GroundedPhrase(np.asarray(base_box, float), 1.0),
                        image_size=(obs.width, obs.height), instruction=rec.instruction)
    return est.estimate(obs, g, rec.instruction)


def _refused_or_flagged(est, obs, rec, target_box, base_box):  # type: ignore[no-untyped-def]
    """Why the result is not trusted: the typed error the pose stage raised, the orchestrator's
    flag on its result (a pose outside the working range), or a target score below 0.5; else
    None, with the pose it gave."""
    from cell.core.errors import CellError
    from cell.core.plausibility import pose_problem

    try:
        p = _estimate(est, obs, rec, target_box, base_box)
    except CellError as exc:
        return type(exc).__name__, None
    why = pose_problem(p, obs.camera.T_world_cam) or (f"score {p.target_score:.2f}" if p.target_score < 0.5 else None)
    return why, p


def test_the_pose_stage_refuses_a_box_on_empty_table(lanpose, views) -> None:  # type: ignore[no-untyped-def]
    for rgb, depth, rec, tb, bb, empty in views:
        why, _ = _refused_or_flagged(lanpose, _observe(rgb, depth, rec), rec, empty, bb)
        assert why == "PoseEstimationFailed", (rec.index, why)


def test_a_4px_box_gives_no_far_pose_with_full_score(lanpose, views) -> None:  # type: ignore[no-untyped-def]
    """A 4×4 px box, on the target or on empty table, with and without depth: a typed error, a
    flagged pose, a low score, or a pose within 5 cm of the true target; never a confident pose
    somewhere else. (A 4×4 px box passes the orchestrator's grounding check, so this is what an
    episode would act on.)"""
    bad = []
    for rgb, depth, rec, tb, bb, empty in views:
        true_t = next(d for d in rec.instances if d["role"] == "target")["T"][:3, 3]
        c, e = (tb[:2] + tb[2:]) / 2, empty[:2] + 28
        for where, at in (("target", c), ("empty table", e)):
            for d in (depth, None):
                why, p = _refused_or_flagged(lanpose, _observe(rgb, d, rec), rec, [*(at - 2), *(at + 2)], bb)
                if why is None and not (where == "target" and np.linalg.norm(p.T_cam_target[:3, 3] - true_t) < 0.05):
                    bad.append((rec.index, where, "rgb-d" if d is not None else "rgb",
                                np.round(p.T_cam_target[:3, 3], 3).tolist(), round(p.target_score, 3)))
    assert not bad, bad


def test_the_pose_stage_itself_refuses_a_whole_image_box(lanpose, views) -> None:  # type: ignore[no-untyped-def]
    """Handed a whole-image target box (as ``cell eval pose --grounding`` or any caller of
    ``estimate`` may), the pose stage raises a typed error or gives a flagged pose or a low score.
    (In an episode the orchestrator already stops such a box at the grounding step.)"""
    bad = []
    for rgb, depth, rec, tb, bb, empty in views:
        for d in (depth, None):
            why, p = _refused_or_flagged(lanpose, _observe(rgb, d, rec), rec, [0, 0, rec.width, rec.height], bb)
            if why is None:
                bad.append((rec.index, "rgb-d" if d is not None else "rgb", np.round(p.T_cam_target[:3, 3], 3).tolist(),
                            round(p.target_score, 3)))
    assert not bad, bad


def test_a_half_size_image_with_consistent_intrinsics_gives_the_same_pose(lanpose, views) -> None:  # type: ignore[no-untyped-def]
    import cv2
    from cell.core.metrics import rotation_error_deg

    for rgb, depth, rec, tb, bb, _ in views:
        K2 = rec.K.copy()
        K2[:2] /= 2.0
        small = cv2.resize(rgb, (rec.width // 2, rec.height // 2), interpolation=cv2.INTER_AREA)
        small_depth = cv2.resize(depth, (rec.width // 2, rec.height // 2), interpolation=cv2.INTER_NEAREST)
        for d_full, d_half in ((depth, small_depth), (None, None)):
            full = _estimate(lanpose, _observe(rgb, d_full, rec), rec, tb, bb)
            half = _estimate(lanpose, _observe(small, d_half, rec, K2), rec, tb / 2, bb / 2)
            for name, role in (("T_cam_target", "target"), ("T_cam_base", "base")):
                A, B = getattr(full, name), getattr(half, name)
                kind = next(d["type"] for d in rec.instances if d["role"] == role)
                dt = np.linalg.norm(A[:3, 3] - B[:3, 3])
                ang = rotation_error_deg(B[:3, :3], A[:3, :3], kind)  # up to the block's symmetries
                # RGB-D: the same pose to 5 mm; RGB alone: within 3 % of the distance (the network's
                # own scatter on a resampled image; a focal length SITE ignored would double it)
                tol = 0.005 if d_full is not None else 0.03 * float(A[2, 3])
                assert dt < tol and ang < 3.0, (rec.index, name, kind, d_full is not None, dt, ang)


# --- an eval interrupted before its first row --------------------------------------------------

def test_a_run_folder_without_rows_still_has_a_matching_summary(tmp_path: Path) -> None:
    """The interrupt message says "summary.json matches them" also when no episode finished; the
    folder should then hold a summary of zero episodes, not none."""
    from cell.core.cli.eval_cmd import summarize
    from cell.core.cli.run_folder import RunFolder

    folder = RunFolder(tmp_path / "run", {"episodes": 3}, summarize=summarize)
    folder.close()  # what an interrupt during the first episode leaves
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["episodes"] == 0

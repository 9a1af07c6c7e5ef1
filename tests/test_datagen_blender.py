"""cell datagen --renderer blender: the photoreal renderer end to end on tiny images.

Blender (bpy) runs only in subprocesses: importing it starts threads, and the datagen worker pool
forks the test process. Images are tiny (160×120 for the datasets, 320×240 for the alignment
checks) with one Cycles sample and no denoiser, so the module runs in well under a minute.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cell.core.cli.main import main
from cell.core.datagen import bop
from cell.core.errors import ValidationError
from cell.plugins.hardware.pybullet.datagen.config import BLENDER_DEVICES, RENDERERS, BlenderConfig, DatagenConfig

HAS_BPY = importlib.util.find_spec("bpy") is not None
needs_bpy = pytest.mark.skipif(not HAS_BPY, reason="Blender's Python module bpy is not installed (cell-assembly[photoreal])")
BLOCKER = Path(__file__).parent / "fixtures" / "without_extras"

N, SEED = 2, 5
COMMON = ["--images", str(N), "--shard-size", "1", "--width", "160", "--seed", str(SEED), "--split", "train",
          "--no-progress", "--json"]
BLENDER = ["--renderer", "blender", "--samples", "1", "--no-denoise"]
ANNOTATION_FILES = ("scene_camera.json", "scene_gt.json", "scene_gt_info.json", "scene_grounding.json",
                    "shard_summary.json")


def _cli(*args: str, env: dict[str, str] | None = None, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    e = dict(os.environ, OMP_NUM_THREADS="1")
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "cell.core.cli.main", "datagen", *args], capture_output=True,
                          text=True, env=e, timeout=timeout)


@pytest.fixture(scope="module")
def photoreal(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("blender") / "ds"
    r = _cli("--out", str(out), *COMMON, *BLENDER, "--workers", "2")
    assert r.returncode == 0, r.stderr[-3000:]
    rep = json.loads(r.stdout)  # nothing but the summary on stdout: Blender's console output is kept off it
    assert rep["rendered"] == N
    return out


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny") / "ds"
    r = _cli("--out", str(out), *COMMON, "--workers", "1")
    assert r.returncode == 0, r.stderr[-3000:]
    return out


PBR = "train_pbr"
"""The folder of a ``--split train`` rendered by Cycles: BOP's name for physically-based training images."""


def _annotation_bytes(root: Path, folder: str) -> dict[str, bytes]:
    """Every annotation file of a dataset (BOP json, visible masks, the grounding file) by path,
    with the split's folder name in file paths and captions read as ``train``."""
    def read(path: Path) -> bytes:
        return path.read_bytes().replace(folder.encode(), b"train")
    files = {"grounding_train.json": read(root / f"grounding_{folder}.json")}
    for scene in bop.split_scenes(root, folder):
        for name in ANNOTATION_FILES:
            files[f"{scene.name}/{name}"] = read(scene / name)
        for m in sorted((scene / "mask_visib").iterdir()):
            files[f"{scene.name}/mask_visib/{m.name}"] = m.read_bytes()
    return files


@needs_bpy
def test_cli_renders_a_valid_dataset(photoreal: Path, capsys) -> None:
    meta = json.loads((photoreal / "dataset.json").read_text())["splits"][PBR]
    assert meta["complete"] and meta["config"]["renderer"] == "blender"
    assert meta["config"]["blender"]["samples"] == 1 and meta["config"]["blender"]["denoise"] is False
    assert main(["datagen", "check", str(photoreal)]) == 0
    assert "ok" in capsys.readouterr().out
    rgb = bop.read_rgb(photoreal / PBR / "000000" / "rgb" / "000000.jpg")
    assert rgb.shape == (120, 160, 3)
    assert not (photoreal / "train").exists()
    params = json.loads((photoreal / "dataset_params.json").read_text())["splits"][PBR]
    assert (params["split"], params["split_type"], params["rgb_ext"]) == ("train", "pbr", ".jpg")


@needs_bpy
def test_annotations_equal_the_tinyrenderer_ones(photoreal: Path, simulated: Path) -> None:
    """Scenes, poses, boxes, visible masks, pixel counts, captions and splits come from the
    simulator pass for both renderers: every annotation file is byte-identical."""
    a, b = _annotation_bytes(photoreal, PBR), _annotation_bytes(simulated, "train")
    assert sorted(a) == sorted(b) and len(a) > 2 * N
    assert [k for k in a if a[k] != b[k]] == []
    cam = json.loads((photoreal / "camera.json").read_text())
    assert cam == json.loads((simulated / "camera.json").read_text())


@needs_bpy
def test_images_are_blenders_and_depth_agrees(photoreal: Path, simulated: Path) -> None:
    for im in range(N):
        scene = bop.scene_name(im)
        ra = bop.read_rgb(photoreal / PBR / scene / "rgb" / "000000.jpg").astype(np.float32)
        rb = bop.read_rgb(simulated / "train" / scene / "rgb" / "000000.jpg").astype(np.float32)
        assert float(np.abs(ra - rb).mean()) > 8.0  # another renderer, not the TinyRenderer image again
        da = bop.read_depth(photoreal / PBR / scene / "depth" / "000000.png", 0.1)
        db = bop.read_depth(simulated / "train" / scene / "depth" / "000000.png", 0.1)
        assert not np.array_equal(da, db)
        both = (da > 0) & (db > 0)
        assert both.mean() > 0.9
        assert float(np.median(np.abs(da[both] - db[both]))) < 0.002


@needs_bpy
def test_killed_run_resumes_with_identical_files(photoreal: Path, tmp_path: Path) -> None:
    """Killed after its first shard, a one-worker run with another thread count resumes and ends with
    the files of the uninterrupted two-worker run (annotations and images)."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "cell.core.cli.main", "datagen", "--out", str(out), *COMMON, *BLENDER,
           "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=dict(os.environ, OMP_NUM_THREADS="1"))
    t0 = time.time()
    while time.time() - t0 < 120 and not (out / PBR / "000000").exists():
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 1 <= len(bop.split_scenes(out, PBR)) <= N
    r = _cli("--out", str(out), *COMMON, *BLENDER, "--workers", "1", "--blender-threads", "1")
    assert r.returncode == 0, r.stderr[-3000:]
    assert not list((out / PBR).glob(".tmp-*"))
    a, b = _annotation_bytes(out, PBR), _annotation_bytes(photoreal, PBR)
    assert sorted(a) == sorted(b) and [k for k in a if a[k] != b[k]] == []
    for s in bop.split_scenes(out, PBR):
        assert (s / "rgb" / "000000.jpg").read_bytes() == (photoreal / PBR / s.name / "rgb" / "000000.jpg").read_bytes()



@needs_bpy
def test_a_rerun_with_other_render_settings_is_refused(photoreal: Path, capsys) -> None:
    """More samples would change the images: refused like any other change (checked before
    anything is rendered, so bpy is not imported here)."""
    args = ["datagen", "--out", str(photoreal), *COMMON, "--renderer", "blender", "--samples", "2", "--no-denoise"]
    assert main(args) == 1
    assert "different config" in capsys.readouterr().err


PROBE = r'''
import json, sys
import numpy as np, cv2
from cell.core.datagen.annotate import mask_bbox
from cell.plugins.hardware.pybullet.datagen.config import BlenderConfig, DatagenConfig
from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator
from cell.plugins.hardware.pybullet.datagen.randomize import OCCLUDER_SEG
from cell.plugins.hardware.pybullet.datagen.blender.scene import PLANE_INDEX
from cell.plugins.hardware.pybullet.datagen.blender import camera
from cell.plugins.hardware.pybullet.datagen.blender.runtime import fresh_scene, load_bpy
from cell.core.blocks.catalog import get_block

def box_iou(a, b):
    ax1, ay1, bx1, by1 = a[0] + a[2], a[1] + a[3], b[0] + b[2], b[1] + b[3]
    iw = max(0, min(ax1, bx1) - max(a[0], b[0])); ih = max(0, min(ay1, by1) - max(a[1], b[1]))
    inter = iw * ih
    return inter / (a[2] * a[3] + b[2] * b[3] - inter)

out = {}
# 1. the camera alone: Blender's own projection of random points vs K (non-square pixels, off-centre)
bpy = load_bpy()
sc = fresh_scene(bpy)
K = np.array([[101.0, 0.0, 41.3], [0.0, 93.0, 39.6], [0.0, 0.0, 1.0]]); W, H = 96, 72
rng = np.random.default_rng(0)
from scipy.spatial.transform import Rotation
T = np.eye(4); T[:3, :3] = Rotation.random(random_state=1).as_matrix(); T[:3, 3] = [0.3, -0.2, 0.5]
cam = camera.add_camera(bpy, sc, camera.blender_camera(K, W, H), T, near=0.01, far=10.0)
bpy.context.view_layer.update()
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Vector
err = []
for _ in range(50):
    p_cam = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.3, 2.0)])
    p_w = T[:3, :3] @ p_cam + T[:3, 3]
    uv = K @ p_cam; uv = uv[:2] / uv[2]
    v = world_to_camera_view(sc, cam, Vector(p_w.tolist()))
    u_b, v_b = v.x * W - 0.5, (1.0 - v.y) * H - 0.5  # Blender's continuous image coordinates -> OpenCV pixels
    err.append(max(abs(u_b - uv[0]), abs(v_b - uv[1]), abs(v.z - p_cam[2]) * 1000))
out["camera_max_err"] = float(max(err))
# 2. rendered images of the datagen: masks, boxes, corners, depth
cfg = DatagenConfig(width=320, height=240, renderer="blender", blender=BlenderConfig(samples=1, denoise=False))
gen = ImageGenerator(cfg)
out["box_iou"], out["mask_iou"], out["obj_box_iou"], out["corner_hits"], out["table_dz"] = [], [], [], [], []
for index in (0, 1):
    s = gen.generate(int(sys.argv[1]), index)
    shot, ref = gen.last_photo, gen.last_reference
    occluded = ref.segmentation == OCCLUDER_SEG
    for inst in s.instances:
        if inst.px_count_visib < 200:
            continue
        rendered = (shot.index == inst.block_id) & ~occluded
        out["box_iou"].append(box_iou(mask_bbox(rendered), inst.bbox_visib))
        out["mask_iou"].append(float((rendered & inst.mask_visib).sum() / (rendered | inst.mask_visib).sum()))
        if inst.visib_fract > 0.9:
            out["obj_box_iou"].append(box_iou(mask_bbox(rendered), inst.bbox_obj))
        # the block's mesh corners projected with K land on the block in the render where they are visible
        V = get_block(inst.type).mesh.vertices @ inst.T_cam_block[:3, :3].T + inst.T_cam_block[:3, 3]
        uv = (V @ s.K.T)[:, :2] / V[:, 2:3]
        for (u, v), z in zip(np.rint(uv).astype(int), V[:, 2]):
            if 1 <= u < 319 and 1 <= v < 239 and not occluded[v, u] and z <= shot.depth[v, u] + 0.002:
                out["corner_hits"].append(bool((shot.index[v - 1:v + 2, u - 1:u + 2] == inst.block_id).any()))
    table = (shot.index == PLANE_INDEX) & (ref.segmentation == gen.world.scene.plane_body) & ~occluded
    table = cv2.erode(table.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    out["table_dz"].append(float(np.median(np.abs(shot.depth[table] - ref.depth[table]))))
    out["table_px"] = int(table.sum())
gen.close()
# 3. the D435i model on the Blender depth: holes, 1 mm units, close to Cycles' depth elsewhere
cfg = DatagenConfig(width=160, height=120, sensor="d435i", renderer="blender",
                    blender=BlenderConfig(samples=1, denoise=False))
gen = ImageGenerator(cfg)
s = gen.generate(int(sys.argv[1]), 0)
ideal, real = gen.last_photo.depth, s.depth
both = (ideal > 0) & (real > 0)
out["d435i_holes"] = float(((ideal > 0) & (real == 0)).mean())
out["d435i_mm_units"] = bool(np.allclose(real[both] * 1000.0, np.round(real[both] * 1000.0), atol=1e-3))
out["d435i_median_dz"] = float(np.median(np.abs(real[both] - ideal[both])))
gen.close()
print("PROBE" + json.dumps(out))
'''


@pytest.fixture(scope="module")
def probe(tmp_path_factory) -> dict:
    script = tmp_path_factory.mktemp("probe") / "probe.py"
    script.write_text(PROBE)
    r = subprocess.run([sys.executable, str(script), "11"], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert r.returncode == 0, r.stderr[-3000:]
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("PROBE"))
    return json.loads(line[len("PROBE"):])


@needs_bpy
def test_blender_camera_projects_like_K(probe: dict) -> None:
    """Blender's projection of the converted camera equals K's (px; the z error in mm) for an
    off-centre principal point and non-square pixels."""
    assert probe["camera_max_err"] < 1e-3


@needs_bpy
def test_rendered_blocks_are_where_the_annotations_say(probe: dict) -> None:
    assert len(probe["box_iou"]) >= 3
    assert min(probe["box_iou"]) >= 0.9, probe["box_iou"]
    assert min(probe["mask_iou"]) >= 0.9, probe["mask_iou"]
    assert probe["obj_box_iou"] and min(probe["obj_box_iou"]) >= 0.9, probe["obj_box_iou"]
    assert len(probe["corner_hits"]) >= 8 and np.mean(probe["corner_hits"]) >= 0.95


@needs_bpy
def test_d435i_model_applies_to_the_blender_depth(probe: dict) -> None:
    assert 0.0 < probe["d435i_holes"] < 0.5 and probe["d435i_mm_units"]
    assert probe["d435i_median_dz"] < 0.005


@needs_bpy
def test_cycles_depth_is_the_simulators_z_depth(probe: dict) -> None:
    """Cycles' Depth pass is planar z (not the ray length): on the table it agrees with the
    TinyRenderer's depth of the same scene to well under 2 mm."""
    assert probe["table_px"] > 1000
    assert max(probe["table_dz"]) < 0.002, probe["table_dz"]


def test_missing_bpy_names_the_install_command(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    r = _cli("--out", str(out), "--images", "1", "--renderer", "blender", "--no-progress",
             env={"PYTHONPATH": str(BLOCKER)})
    assert r.returncode == 1, r.stdout + r.stderr
    assert 'pip install "cell-assembly[photoreal]"' in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_blender_options_need_the_blender_renderer(tmp_path: Path) -> None:
    assert main(["datagen", "--out", str(tmp_path / "x"), "--images", "1", "--samples", "4"]) == 2
    assert main(["datagen", "--out", str(tmp_path / "x"), "--images", "1", "--renderer", "blender",
                 "--samples", "0"]) == 2
    assert not (tmp_path / "x").exists()


def test_config_round_trip_and_resume_identity() -> None:
    from cell.plugins.hardware.pybullet.datagen.generator import _same_config
    cfg = DatagenConfig(renderer="blender", blender=BlenderConfig(samples=3, denoise=False))
    assert DatagenConfig.from_dict(cfg.to_dict()) == cfg
    old = DatagenConfig().to_dict()  # a split written before the renderer settings existed
    del old["renderer"], old["blender"]
    assert _same_config(old, DatagenConfig()) and not _same_config(old, cfg)
    faster = DatagenConfig(renderer="blender", blender=BlenderConfig(samples=3, denoise=False, threads=7, device="OPTIX"))
    assert _same_config(cfg.to_dict(), faster)  # device and threads change the speed, not the data
    assert not _same_config(cfg.to_dict(), DatagenConfig(renderer="blender", blender=BlenderConfig(samples=4)))
    with pytest.raises(ValidationError):
        BlenderConfig(samples=0)
    with pytest.raises(ValidationError):
        BlenderConfig(device="GPU")
    with pytest.raises(ValidationError):
        DatagenConfig(renderer="povray")


def test_cli_device_choices_follow_the_config() -> None:
    import argparse

    from cell.plugins.hardware.pybullet import datagen_cmd
    parser = argparse.ArgumentParser()
    datagen_cmd.add_parser(parser.add_subparsers())
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices["datagen"]
    opts = {o: a for a in sub._actions for o in a.option_strings}
    assert tuple(opts["--blender-device"].choices) == BLENDER_DEVICES
    assert tuple(opts["--renderer"].choices) == RENDERERS


CAPTURE_PROBE = r'''
import json, sys
import numpy as np
from cell.core.stages import StageContext
from cell.plugins.hardware.pybullet.driver import PyBulletConfig, PyBulletDriver

def capture(renderer, sensor="ideal"):
    d = PyBulletDriver(PyBulletConfig(renderer=renderer, blender_samples=1, blender_threads=1, sensor=sensor,
                                      width=160, height=120, fx=152.5, fy=152.5, cx=80.0, cy=60.0))
    d.setup(StageContext())
    d.world.reset(int(sys.argv[1]))
    d.world.robot.reset_joints(d.world.survey_q[0])
    o = d.capture()
    d.close()
    return o

ras, photo, again = capture("tinyrenderer"), capture("blender"), capture("blender")
real = capture("blender", "d435i")
both = (ras.depth > 0) & (photo.depth > 0)
out = {"shape": list(photo.rgb.shape), "dtype": str(photo.rgb.dtype),
       "rgb_diff": float(np.abs(photo.rgb.astype(float) - ras.rgb.astype(float)).mean()),
       "depth_dz": float(np.median(np.abs(photo.depth[both] - ras.depth[both]))), "both": float(both.mean()),
       "repeat": bool(np.array_equal(photo.rgb, again.rgb) and np.array_equal(photo.depth, again.depth)),
       "pose_same": bool(np.allclose(photo.camera.T_world_cam, ras.camera.T_world_cam)),
       "d435i_holes": float((real.depth == 0).mean()),
       "d435i_mm": bool(np.allclose(real.depth[real.depth > 0] * 1000, np.round(real.depth[real.depth > 0] * 1000),
                                    atol=1e-3))}
print("RESULT " + json.dumps(out))
'''


@needs_bpy
def test_driver_captures_photoreal_images_of_the_same_scene() -> None:
    """``[pybullet] renderer = "blender"``: an episode's capture is Cycles' image of the scene the
    rasteriser sees, from the same pose, with depth agreeing, repeatable, and the D435i model on top."""
    r = subprocess.run([sys.executable, "-c", CAPTURE_PROBE, "3"], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT "))[7:])
    assert res["shape"] == [120, 160, 3] and res["dtype"] == "uint8"
    assert res["rgb_diff"] > 8.0 and res["pose_same"] and res["repeat"]
    assert res["both"] > 0.9 and res["depth_dz"] < 0.002
    assert 0.0 < res["d435i_holes"] < 0.5 and res["d435i_mm"]


def test_driver_renderer_settings_are_checked() -> None:
    from cell.core.errors import ConfigError
    from cell.plugins.hardware.pybullet.driver import PyBulletConfig
    for bad in ({"renderer": "cycles"}, {"blender_samples": 0}, {"blender_threads": -1}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            PyBulletConfig(**bad)


def test_photoreal_episodes_without_bpy_name_the_install_command(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "cell.core.cli.main", "run", "--plugins",
                        "oracle-grounding,oracle-pose,pybullet", "--seed", "3", "--set", "pybullet.renderer=blender"],
                       capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(BLOCKER)))
    assert r.returncode != 0
    assert 'pip install "cell-assembly[photoreal]"' in r.stdout + r.stderr, r.stdout[-2000:] + r.stderr[-2000:]
    assert "Traceback" not in r.stderr
